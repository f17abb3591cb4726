"""Shared helpers of the benchmarks: where results go and what every result records.

Timings are reported as ratios against a baseline measured in the same run (never as absolute
pass/fail limits), with the machine they ran on.
"""
from __future__ import annotations

import json
import os
import platform
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parent / 'results'


def machine() -> dict[str, Any]:
    """What the numbers were measured on."""
    cpu = ''
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                cpu = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    return {'cpu': cpu, 'cores': os.cpu_count(), 'python': platform.python_version(),
            'platform': platform.platform()}


def stop_process_groups(procs, timeout: float = 5.0) -> None:
    """SIGINT each still-running process's group (each started with ``start_new_session``),
    wait, SIGKILL what has not ended within ``timeout`` s."""
    procs = list(procs)
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout)


def write_result(name: str, data: dict[str, Any]) -> Path:
    """Write ``bench/results/NAME.json`` with the machine and the time of the run added."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    out = {'benchmark': name, 'date': time.strftime('%Y-%m-%dT%H:%M:%S%z'), 'machine': machine(), **data}
    path = RESULTS / f'{name}.json'
    tmp = path.with_suffix('.json.tmp')
    tmp.write_text(json.dumps(out, indent=2, default=float) + '\n')
    os.replace(tmp, path)
    return path


def table(rows: list[dict[str, Any]], columns: list[str] | None = None, floatfmt: str = '.3g') -> str:
    """A plain-text table of ``rows`` (dicts) for the terminal."""
    if not rows:
        return '(no rows)'
    columns = columns or list(rows[0].keys())

    def fmt(v: Any) -> str:
        return format(v, floatfmt) if isinstance(v, float) else str(v)

    cells = [[fmt(r.get(c, '')) for c in columns] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(columns)]
    line = '  '.join(c.ljust(w) for c, w in zip(columns, widths))
    sep = '  '.join('-' * w for w in widths)
    body = '\n'.join('  '.join(v.ljust(w) for v, w in zip(row, widths)) for row in cells)
    return f'{line}\n{sep}\n{body}'


def fast_stage_scene(scene_name: str, directory: Path) -> tuple[Path, dict[str, Any]]:
    """The installed scene ``scene_name`` with the rotary stage at 4 rad/s (8 rad/s²), written
    to ``directory/scene.yaml`` (so that positioning runs are not paced by the stage's 1 rad/s):
    ``(path, scene dict)``."""
    import yaml
    from ament_index_python.packages import get_package_share_directory

    src = Path(get_package_share_directory('softarm_sim')) / 'scenes' / f'{scene_name}.yaml'
    scene = yaml.safe_load(src.read_text())
    scene['name'] = f'{scene_name}_fast_stage'
    scene['stage'] = {'max_speed': 4.0, 'max_acceleration': 8.0, 'initial_angle': 0.0}
    path = Path(directory) / 'scene.yaml'
    path.write_text(yaml.safe_dump(scene))
    return path, scene
