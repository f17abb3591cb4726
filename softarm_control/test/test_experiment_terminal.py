"""The terminal of an experiment: the progress bar keeps its own line.

A child process draws a :class:`~softarm_control.experiments.terminal.ProgressLine` and, while it
is drawn, writes to stderr the ways a run does: a bringup line (Python ``print``), an rclpy log
line of its own node (rcutils, C, file descriptor 2) and raw bytes on fd 2. Its captured stderr,
read as a terminal shows it, has each of those as a whole line and the bar on lines of its own.
"""
from __future__ import annotations

import re
import subprocess
import sys
import textwrap

from softarm_control.experiments.terminal import visible_lines

CHILD = textwrap.dedent('''
    import os, sys
    import rclpy
    from rclpy.context import Context
    from softarm_control.experiments.terminal import ProgressLine

    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('softarm_experiment', context=ctx)
    with ProgressLine(3, 's_shape', enabled=True) as progress:
        progress.status('starting the simulated graph')
        print('[softarm_bringup] started softarm_sim/sim_hardware (pid 1)', file=sys.stderr, flush=True)
        progress.update(1)
        progress.status('driving')
        node.get_logger().warning('goal refused: test')
        os.write(2, b'raw line on fd 2\\n')
        progress.update(1)
        progress.write('[positioning]   success: a line of the runner')
        progress.update(1)
    print('after the bar', file=sys.stderr, flush=True)
    node.destroy_node()
    rclpy.shutdown(context=ctx)
''')

BAR = re.compile(r'^s_shape: +\d+%\|.*\| \d/3 \[.*\]$')


def test_visible_lines_applies_carriage_returns():
    assert visible_lines('abc\rX\nsecond\r      \rok\nlong\rno') == ['Xbc', 'ok', 'nong']


def test_lines_written_while_the_bar_is_drawn_go_above_it(ros_domain):
    proc = subprocess.run([sys.executable, '-c', CHILD], capture_output=True, timeout=60)
    # (bytes: text mode would turn the bar's carriage returns into newlines)
    err, out = proc.stderr.decode(), proc.stdout.decode()
    assert proc.returncode == 0, err
    lines = [ln for ln in visible_lines(err) if ln]
    others = [ln for ln in lines if not BAR.match(ln)]
    # every other line is whole, nothing of the bar in it
    assert [ln for ln in others if '%|' in ln] == []
    assert '[softarm_bringup] started softarm_sim/sim_hardware (pid 1)' in others
    assert any(ln.endswith('goal refused: test') and '[WARN]' in ln for ln in others), others
    assert 'raw line on fd 2' in others and others[-1] == 'after the bar'
    assert '[positioning]   success: a line of the runner' in out
    # the bar's last state is its last line, after every line written while it was drawn
    assert BAR.match(lines[-2]) and '3/3' in lines[-2]
