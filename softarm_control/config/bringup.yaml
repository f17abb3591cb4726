# softarm_bringup configuration: which executables each mode starts, and their parameters.
#
# modes.<mode>.nodes: PACKAGE/EXECUTABLE, started in this order. Entries that are not ROS nodes
#   (the serial emulators) always run as their own process. {node: PACKAGE/EXECUTABLE,
#   optional: true}: the graph runs on (with a warning) when that node does not start or ends,
#   e.g. a stage that is not plugged in.
# The pipe insertion (Sec. 6.1.1) adds the linear stage: in sim mode sim_hardware serves it with
#   --scene pipe (stage/translate, stage/linear_state, stage/force, sim/pipe_truth); in hardware
#   mode linear_stage is optional (its Tic on /dev/ttyACM2, device 15).
# modes.<mode>.use_sim_time: every node gets use_sim_time (the simulator publishes /clock).
# parameters: a ROS 2 parameters file (keys are node names, `/**` applies to all), passed to
#   every node as --params-file; `--param NODE.NAME:=VALUE` on the command line overrides it.
modes:
  sim:
    use_sim_time: true
    nodes:
      - softarm_sim/sim_hardware
      - softarm_perception/state_estimator
      - softarm_control/configuration_controller
      - softarm_control/positioner
      - softarm_control/arm_visualizer
  hardware:
    use_sim_time: false
    nodes:
      - softarm_perception/mocap_endpoints
      - softarm_perception/state_estimator
      - softarm_drivers/jrk_driver
      - softarm_drivers/rotary_stage
      - {node: softarm_drivers/linear_stage, optional: true}   # pipe insertion only
      - softarm_control/configuration_controller
      - softarm_control/positioner
      - softarm_control/arm_visualizer
  # The whole hardware path minus the wires: the real drivers against byte-exact emulators,
  # the simulator supplying the physics. The emulators are processes serving ptys linked at
  # {run_dir}/jrk0 and {run_dir}/tic0; jrk_driver and rotary_stage open them, publish
  # cylinders/state / stage/state and serve cylinders/stop, stage/stop, stage/rotate;
  # sim_hardware (actuators: external) takes the pistons and gamma from those two topics and
  # simulates gas -> bending -> mechanics -> mocap/endpoints.
  # Time: the emulators (hence the drivers) run on the wall clock, so the whole graph does:
  # use_sim_time false; sim_hardware runs at real time with its mocap/diagnostics stamps on the
  # system clock. It still publishes /clock (the same stamps), which no node of this mode needs.
  emulated:
    use_sim_time: false
    nodes:
      # 16 Jrk G2 (device numbers 0..15) on one bus; feedback 200 = pistons fully retracted with
      # the driver's default calibration (jrk_calibration.yaml: target_at_zero 200).
      - {node: softarm_sim/jrk_emulator, args: [--link, '{run_dir}/jrk0', --initial-feedback, '200']}
      - {node: softarm_sim/tic_emulator, args: [--link, '{run_dir}/tic0']}   # Tic, device 14
      # the linear stage's Tic (device 15) on its own port, as a second USB Tic would be
      - {node: softarm_sim/tic_emulator, args: [--link, '{run_dir}/tic1', --device-number, '15']}
      - softarm_sim/sim_hardware
      - softarm_drivers/jrk_driver
      - softarm_drivers/rotary_stage
      - softarm_drivers/linear_stage
      - softarm_perception/state_estimator
      - softarm_control/configuration_controller
      - softarm_control/positioner
      - softarm_control/arm_visualizer
    parameters:
      sim_hardware:
        ros__parameters:
          actuators: external          # pistons from cylinders/state, gamma from stage/state
      jrk_driver:
        ros__parameters:
          port: '{run_dir}/jrk0'
          baud_rate: 115200
          device_numbers: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15]
          # the emulators are Python processes on a shared host: they answer late under load
          # (real controllers answer within 1 ms); longer waits, fewer "no answer" glitches
          response_timeout: 0.1
      rotary_stage:
        ros__parameters:
          port: '{run_dir}/tic0'
          baud_rate: 115200
          device_number: 14
          homing: zero_here            # the emulated Tic starts at 0: that is gamma = 0
          # as above; and tic_link takes a late answer for the next one (it flushes its input only
          # when part of an answer came), which would garble gamma from then on
          response_timeout: 0.5
      linear_stage:
        ros__parameters:
          port: '{run_dir}/tic1'
          baud_rate: 115200
          device_number: 15
          homing: zero_here            # the emulated Tic starts at 0: position 0
          response_timeout: 0.5        # as rotary_stage's

parameters:
  /**:
    ros__parameters:
      autostart: true
  sim_hardware:
    ros__parameters:
      scene: hanging
