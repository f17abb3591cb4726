"""ROS-free models of the simulated hardware, each steppable from a test or a benchmark.

* :mod:`.cylinders` — the Jrk position loop on each drive cylinder's linear actuator;
* :mod:`.pneumatics` — each channel's closed, isothermal gas volume;
* :mod:`.bistable` — the bistable low-pressure channel behaviour (Sec. 6.2.3);
* :mod:`.mechanics` — the hanging arm: kinematic, quasi-static and PCC Lagrangian dynamics;
* :mod:`.stage` — the rotary stage; :mod:`.mocap` — motion capture;
* :mod:`.pipe` — the pipe scene: the passive arm as an elastic rod in a bent pipe, with friction;
* :mod:`.scene` — scene files; :mod:`.simulator` — all of it, stepped with a fixed step.

No module here imports rclpy.
"""
