"""ROS-free models of the simulated hardware, each steppable from a test or a benchmark.

* :mod:`.jrk_loop` — the Jrk position loop, once for the simulator, the fused step and the Jrk emulator;
* :mod:`.cylinders` — that loop on each drive cylinder's linear actuator, geometry from ``ArmSpec``;
* :mod:`.pneumatics` — each channel's closed, isothermal gas volume;
* :mod:`.mechanics` — the hanging arm: kinematic, quasi-static and PCC Lagrangian dynamics, and
  the actuation moments with the bistable low-pressure channel behaviour (Sec. 6.2.3);
* :mod:`.fused` — cylinders, gas, actuation and arm dynamics as one compiled step;
* :mod:`.stage` — the rotary stage and its motion profile (shared with the Tic emulator);
  :mod:`.mocap` — motion capture;
* :mod:`.pipe` — the pipe scene: the passive arm as an elastic rod in a bent pipe, with friction;
  :mod:`.pipe_trial` — the paper's insertion schedule on it;
* :mod:`.scene` — scene files; :mod:`.simulator` — all of it, stepped with a fixed step;
  :mod:`.precompile` — compiles every shipped scene's step ahead of use.

No module here imports rclpy.
"""
