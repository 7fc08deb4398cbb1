"""From checkpoint to robot: ONNX export (``export``), the ROS 2 drive node over zenoh
(``drive``, with ``cdr``, ``scan`` and ``policy``; no torch) and a simulated robot (``sim_robot``)."""
