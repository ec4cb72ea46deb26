# The test suites' planner without its plan table (ros_harness.start_suite).
/**:
  ros__parameters: {}
planner_node:
  ros__parameters:
    plan_table: false
