# sim/: truth model, virtual robot, force sensor, oracle sensing (controller issue)
