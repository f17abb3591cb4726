"""The ``emulated`` hardware mode: the real drivers against the serial emulators.

``start_emulated_hardware()`` serves 16 emulated Jrk G2 on one bus and one emulated Tic (pty or
``socket://``, paced at the baud rate), with ``linear_stage=True`` a second Tic (device 15, on
its own port ``tic1``, as a second USB Tic would be) for the pipe insertion's linear stage, and
returns the parameter overrides that point ``jrk_driver``, ``rotary_stage`` and ``linear_stage``
at them, for a script or test that composes the two driver
nodes with them (``make_node(parameter_overrides=...)``; ``softarm_bringup --mode emulated`` runs
the same emulators as processes instead, ``config/bringup.yaml``): the whole hardware path runs
except the wires. The emulators publish nothing on ROS; the simulator takes the cylinder displacements from
``cylinders/state`` (``position``, m) and γ from ``stage/state`` (``angle``, rad) instead of
simulating the Jrk and Tic loops itself, and must not publish those topics or serve
``cylinders/stop`` / ``cylinders/enable`` / ``stage/stop`` / ``stage/enable`` / ``stage/rotate``
(the drivers do). The emulated Jrks obey the serial timeout the driver sets, and the emulated Tic
has its command timeout on (1 s), as ``rotary_stage`` requires.
"""
from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from softarm_sim.jrk_emulator import JrkEmulator
from softarm_sim.tic_emulator import TicEmulator


@dataclass
class EmulatedHardware:
    """Running emulators and the driver parameters that reach them."""

    jrk: JrkEmulator
    tic: TicEmulator
    jrk_params: dict = field(default_factory=dict)
    stage_params: dict = field(default_factory=dict)
    _tmp: tempfile.TemporaryDirectory | None = None
    tic_linear: TicEmulator | None = None
    linear_params: dict = field(default_factory=dict)

    def overrides(self, which: str) -> list:
        """``parameter_overrides`` for ``'jrk_driver'``, ``'rotary_stage'`` or ``'linear_stage'``."""
        from rclpy.parameter import Parameter
        params = {'jrk_driver': self.jrk_params, 'linear_stage': self.linear_params}.get(which, self.stage_params)
        return [Parameter(k, value=v) for k, v in params.items()]

    def stop(self) -> None:
        self.jrk.stop()
        self.tic.stop()
        if self.tic_linear is not None:
            self.tic_linear.stop()
        if self._tmp is not None:
            self._tmp.cleanup()


def start_emulated_hardware(mode: str = 'pty', baud: int = 115200, directory: str | None = None,
                            protocol: str = 'g2', crc: bool = False,
                            initial_feedback: float = 200.0, linear_stage: bool = False) -> EmulatedHardware:
    """Start the emulators; ``initial_feedback`` (Jrk units) 200 = pistons fully retracted
    with the default calibration.

    :param mode: ``'pty'`` (symlinks ``jrk0``/``tic0``/``tic1`` in ``directory``) or ``'tcp'``.
    :param linear_stage: also serve the linear stage's Tic (device 15).
    """
    tmp = None
    if mode == 'pty' and directory is None:
        tmp = tempfile.TemporaryDirectory(prefix='softarm-emulated-')
        directory = tmp.name
    link = (lambda name: Path(directory) / name) if mode == 'pty' else (lambda name: None)
    jrk = JrkEmulator(range(16), protocol=protocol, crc=crc, baud=baud, mode=mode, link=link('jrk0'),
                      initial_feedback=initial_feedback).start()
    tic = TicEmulator(14, crc=crc, baud=baud, mode=mode, link=link('tic0')).start()
    hw = EmulatedHardware(jrk, tic, _tmp=tmp)
    hw.jrk_params = {'port': jrk.url, 'baud_rate': baud, 'device_numbers': list(range(16)),
                     'protocol': protocol, 'crc': crc, 'autostart': True}
    hw.stage_params = {'port': tic.url, 'baud_rate': baud, 'device_number': 14, 'crc': crc,
                       'homing': 'zero_here', 'autostart': True}
    if linear_stage:
        hw.tic_linear = TicEmulator(15, crc=crc, baud=baud, mode=mode, link=link('tic1')).start()
        hw.linear_params = {'port': hw.tic_linear.url, 'baud_rate': baud, 'device_number': 15, 'crc': crc,
                            'homing': 'zero_here', 'autostart': True}
    return hw
