"""The search for the robust throw: the fixed-flight sweep and dispatch (`planner`), the
free flight's grid and refines (`free_flight`), and plan tables (`plan_table`)."""
