"""Maps as data: the shipped maps and tasks, ROS occupancy-grid import, geometry, planning, reachability, map generation and evaluation suites (data files beside the code)."""
