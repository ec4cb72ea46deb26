"""The arm: its planar kinematics and dynamics (`arm`, eqs 17, 34-36), a robot description's planar
chain (`description`, Pinocchio), and the kernels' shared compiled helpers (`compiled`)."""
