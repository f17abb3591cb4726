"""One model per concept: the simulator and the serial emulators move their actuators alike.

The Jrk position loop drives the simulator's pistons (m) and each emulated Jrk's feedback
(units, 0..4095 over the actuator's 100 mm); the stage profile drives the simulator's stage (rad)
and the emulated Tic (microsteps). Scaled to the same units, the trajectories agree; a second
copy of either model that drifts from the first (another integration, another arrival rule)
fails here.
"""
from __future__ import annotations

import numpy as np
import pytest

from softarm.arm import ArmSpec
from softarm_sim.jrk_emulator import ACTUATOR_STROKE, JrkDevice
from softarm_sim.models.cylinders import CylinderParams, Cylinders
from softarm_sim.models.stage import RotaryStage, StageParams
from softarm_sim.tic_emulator import TicDevice

SPEC = ArmSpec.default()
UNITS_PER_M = 4095 / ACTUATOR_STROKE
DT = 0.005            # below the emulators' longest integration step: one step per call


@pytest.mark.parametrize('x0, target_units', [(0.01, 2000), (0.07, 300), (0.05, 2050)])
def test_emulated_jrk_moves_as_the_simulated_cylinder(x0, target_units):
    gain = 20.0
    cyl = Cylinders(CylinderParams(stroke=SPEC.cylinder_stroke, area=SPEC.cylinder_area, gain=gain,
                                   load_speed_drop=0.0), 1, x0)
    cyl.set_target([target_units / UNITS_PER_M])
    dev = JrkDevice(0, feedback=x0 * UNITS_PER_M, tau=1.0 / gain, target=target_units)
    dev.halting_active = 0          # commanded: the loop runs
    dev.step(0.0)
    for k in range(1, 800):
        cyl.step(DT)
        dev.step(k * DT)
        assert dev.feedback / UNITS_PER_M == pytest.approx(cyl.x[0], rel=1e-9, abs=1e-12), k
    assert dev.feedback == target_units and cyl.x[0] == target_units / UNITS_PER_M   # both landed


@pytest.mark.parametrize('start, target', [(0.0, 2.0), (0.5, -0.2), (1.0, 1.05)])
def test_emulated_tic_moves_as_the_simulated_stage(start, target):
    microsteps_per_rad = 1000.0
    stage = RotaryStage(StageParams(max_speed=1.0, max_acceleration=2.0, initial_angle=start))
    stage.set_target(target)
    tic = TicDevice(14, position=start * microsteps_per_rad, command_timeout=0.0)
    tic.energized, tic.safe_start = True, False
    tic.max_speed = 10_000_000      # 1000 microsteps/s = 1 rad/s (units of microsteps / 10 000 s)
    tic.max_accel = 200_000         # 2000 microsteps/s² = 2 rad/s² (units of microsteps / 100 s²)
    tic.target_position, tic.planning_mode = round(target * microsteps_per_rad), 1
    tic.step(0.0)
    for k in range(1, 1000):
        if stage.moving:
            stage.step(DT)
        tic.step(k * DT)
        assert tic.position / microsteps_per_rad == pytest.approx(stage.angle, rel=1e-9, abs=1e-9), k
    assert not stage.moving and tic.at_rest and tic.position == tic.target_position
    assert np.isclose(stage.angle, target)
