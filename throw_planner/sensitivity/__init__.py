"""The landing's sensitivities along a motion: the linearization and its adjoint
(`linearization`, eqs 20-58; compiled: `kernel`), the second order (`second_order`), every
model parameter (`model_sensitivity`) and the uncertainty budget (`uncertainty`)."""
