"""rclpy plumbing shared by softarm's nodes, in one place.

:mod:`.node` (``run``: every node's ``main``), :mod:`.lifecycle` (``ManagedNode``: transitions,
autostart, ending safe), :mod:`.params` (typed parameters from one frozen dataclass),
:mod:`.stamps` (ROS time, checked), :mod:`.diagnostics` (``/diagnostics`` statuses),
:mod:`.paths` (a package's data files, installed or in the source tree), :mod:`.safety` (the
latched stop), :mod:`.executors` and :mod:`.actions` (work-arounds of rclpy 7.1 bugs).
"""
