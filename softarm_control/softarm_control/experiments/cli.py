"""``softarm_experiment``: run the paper's experiments, record them, report them (Secs. 6.2–6.3).

::

    softarm_experiment s_shape [--trials N] [--seed K] [--scene NAME|FILE] [--out DIR] [--attach]
    softarm_experiment c_shape ...
    softarm_experiment sine_tracking ... [--duration S] [--conditions exp1_w0.63,...]
    softarm_experiment positioning [--trials N] [--seed K] [--scene NAME|FILE] [--out DIR]
    softarm_experiment pipe_insertion [--trials N] [--scene pipe|FILE] [--out DIR] [--no-rotation]
    softarm_experiment report BAGDIR [--out DIR]

``pipe_insertion`` (Sec. 6.1.1, Figs. 20-21) runs on the pipe scene with its own runner and
analysis: :mod:`~softarm_control.experiments.pipe_insertion`.

An experiment brings up the simulated graph by itself or, with ``--attach``, uses a graph that
is already running (not for positioning: the ball moves between trials, which needs the
simulator), records one bag (``DIR/bag``, rosbag2 MCAP), drives the arm through
:class:`~softarm_control.commander.SoftArmCommander` and then computes everything **from the
bag** (:mod:`~softarm_control.experiments.runner`): ``DIR/summary.json``, ``DIR/trials.csv``,
the plots ``DIR/<name>_*.png`` and a table against the paper. ``report`` does the same on any
recorded bag. A bag whose writer was killed (cut at any byte) is reported from its complete
records: the table says it was truncated and ``summary.json``'s ``bag_contents`` holds the bytes
cut and the message counts as read (``metadata.yaml``'s stop at the writer's last flush).

Exit status: 0 when every trial reached its goal, 1 when one failed, 2 for bad input (unknown
experiment or scene, output directory not writable, options the experiment does not take),
130 after Ctrl-C (the bag and a partial summary are kept).
"""
from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from softarm_control.experiments.definitions import EXPERIMENTS, ExperimentError, make_spec, sine_labels
from softarm_control.experiments.runner import KNOWN_SCENES, RunOptions, installed_scenes, run_experiment


class UsageError(ValueError):
    """Bad command-line input; reported at once with exit status 2."""


def check_scene(scene: str) -> str:
    """Accept a scene name the simulator has, or an existing scene file.

    :raises UsageError: otherwise, naming the scenes there are.
    """
    if Path(scene).suffix in ('.yaml', '.yml'):
        if not Path(scene).is_file():
            raise UsageError(f'scene file {scene} does not exist')
        return str(Path(scene).resolve())
    names = set(installed_scenes()) or set(KNOWN_SCENES)
    if scene not in names:
        raise UsageError(f'unknown scene {scene!r}; choose one of {", ".join(sorted(names))} or give a .yaml file')
    return scene


def prepare_out(out: Path) -> Path:
    """Make ``out`` ready: create it, check it is writable, clear a previous run's results.

    A directory holding a previous ``summary.json`` is reused (its bag, plots and tables are
    replaced); one holding a ``bag/`` of unknown origin is refused.

    :raises UsageError: if it cannot be created or written, or would overwrite a foreign bag.
    """
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / '.softarm_write_probe'
        probe.write_text('ok')
        probe.unlink()
    except OSError as exc:
        raise UsageError(f'output directory {out} cannot be written: {exc.strerror or exc}') from None
    if (out / 'bag').exists():
        if not (out / 'summary.json').exists():
            raise UsageError(f'{out / "bag"} exists and is not a softarm_experiment result; '
                             'choose another --out')
        print(f'replacing the previous results in {out}', file=sys.stderr)
        shutil.rmtree(out / 'bag')
        for p in [out / 'summary.json', out / 'trials.csv', *out.glob('*.png')]:
            p.unlink(missing_ok=True)
    return out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='softarm_experiment', description=__doc__.split('\n\n')[0])
    p.add_argument('name', metavar='NAME', help=f'{", ".join(EXPERIMENTS)} (or: report BAGDIR)')
    p.add_argument('--trials', type=int, default=None, help="number of trials (default: the paper's)")
    p.add_argument('--seed', type=int, default=None, help="simulator seed (default: the scene's; "
                                                          'positioning: seeds its targets, default 0)')
    p.add_argument('--scene', default=None, help='simulator scene name or file (default: hanging; '
                                                 'sine_tracking for the sine experiment)')
    p.add_argument('--out', type=Path, default=None, help='output directory (default results/NAME)')
    p.add_argument('--attach', action='store_true', help='use the graph that is running (hardware) '
                                                         'instead of starting the simulated one')
    p.add_argument('--real-time-factor', type=float, default=-1.0,
                   help="simulator speed, sim s per wall s (0 = as fast as possible; default: the scene's)")
    p.add_argument('--trial-timeout', type=float, default=None,
                   help='s a goal may take (default 60; positioning: 400 s of wall time per trial)')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    p.add_argument('--duration', type=float, default=None, metavar='S',
                   help='sine_tracking: s per condition (> 0; default: one period of the wave, at '
                        'least 20 s, plus the offset ramp for Experiment 3)')
    p.add_argument('--no-rotation', action='store_true', help='pipe_insertion: the base does not turn')
    p.add_argument('--conditions', default=None, metavar='LABELS',
                   help='sine_tracking: comma-separated conditions to run (default: all of '
                        + ', '.join(sine_labels()) + ')')
    return p


def report_main(argv: list[str]) -> int:
    """``softarm_experiment report BAGDIR [--out DIR]``."""
    from softarm_control.bag import BagError
    from softarm_control.experiments.report import print_result, write_report

    p = argparse.ArgumentParser(prog='softarm_experiment report',
                                description='recompute metrics and plots from a recorded bag')
    p.add_argument('bagdir', type=Path)
    p.add_argument('--out', type=Path, default=None, help='where to write (default: the bag\'s parent)')
    a = p.parse_args(argv)
    if not a.bagdir.exists():
        print(f'softarm_experiment report: {a.bagdir} does not exist', file=sys.stderr)
        return 2
    out = a.out or a.bagdir.resolve().parent
    try:
        out.mkdir(parents=True, exist_ok=True)
        summary = write_report(a.bagdir, out)
    except (BagError, ValueError, OSError) as exc:
        print(f'softarm_experiment report: {exc}', file=sys.stderr)
        return 2
    print_result(summary, out)
    return 0


def _positioning_options(opts) -> None:
    """:raises UsageError: for what positioning cannot do (refused, not ignored)."""
    if opts.attach:
        raise UsageError('positioning: --attach is not supported (the ball moves between trials, '
                         'which needs the simulator)')
    unused = [flag for flag, given in (('--real-time-factor', opts.real_time_factor != -1.0),
                                       ('--duration', opts.duration is not None),
                                       ('--conditions', opts.conditions is not None)) if given]
    if unused:
        raise UsageError(f'positioning does not take {", ".join(unused)} (each trial runs the '
                         'ball scene in lockstep until the goal is reached or --trial-timeout)')
    if opts.trials is not None and opts.trials < 1:
        raise UsageError(f'--trials must be >= 1, not {opts.trials}')


PIPE_INSERTION = 'pipe_insertion'


def _pipe_main(opts) -> int:
    """``softarm_experiment pipe_insertion`` (:mod:`~softarm_control.experiments.pipe_insertion`)."""
    from softarm_control.experiments.pipe_insertion import PipeInsertionSpec, run

    try:
        unused = [flag for flag, given in (('--attach', opts.attach), ('--seed', opts.seed is not None),
                                           ('--duration', opts.duration is not None),
                                           ('--conditions', opts.conditions is not None)) if given]
        if unused:
            raise UsageError(f'pipe_insertion does not take {", ".join(unused)}')
        spec = PipeInsertionSpec(trials=10 if opts.trials is None else opts.trials,
                                 revolutions=0.0 if opts.no_rotation else 2.43,
                                 **({} if opts.trial_timeout is None else {'trial_timeout': opts.trial_timeout}))
        scene = check_scene(opts.scene or 'pipe')
        out = prepare_out(opts.out or Path('results') / PIPE_INSERTION)
    except (UsageError, ValueError) as exc:
        print(f'softarm_experiment: {exc}', file=sys.stderr)
        return 2
    return run(spec, scene, out, opts.real_time_factor)


def main(args: list[str] | None = None) -> int:
    """Entry point of ``softarm_experiment`` (see the module docstring)."""
    argv = list(sys.argv[1:] if args is None else args)
    if argv and argv[0] == 'report':
        return report_main(argv[1:])
    opts = build_parser().parse_args(argv)
    conditions = None
    if opts.name == PIPE_INSERTION:
        return _pipe_main(opts)
    try:
        if opts.no_rotation:
            raise UsageError('--no-rotation is for pipe_insertion only')
        if opts.name not in EXPERIMENTS:
            raise UsageError(f'unknown experiment {opts.name!r}; choose one of {", ".join(EXPERIMENTS)}, '
                             f'{PIPE_INSERTION} or "report BAGDIR"')
        if opts.trial_timeout is not None and not opts.trial_timeout > 0:
            raise UsageError(f'--trial-timeout must be > 0 s, not {opts.trial_timeout}')
        if opts.name == 'positioning':
            _positioning_options(opts)
            scene = check_scene(opts.scene or 'ball')
        else:
            conditions = None if opts.conditions is None else \
                tuple(c.strip() for c in opts.conditions.split(',') if c.strip())
            make_spec(opts.name, opts.trials, opts.duration, conditions)  # validates the options
            scene = opts.scene or ('sine_tracking' if opts.name == 'sine_tracking' else 'hanging')
            scene = None if opts.attach else check_scene(scene)
        out = prepare_out(opts.out or Path('results') / opts.name)
    except (UsageError, ExperimentError) as exc:
        print(f'softarm_experiment: {exc}', file=sys.stderr)
        return 2
    return run_experiment(RunOptions(opts.name, opts.trials, opts.seed, scene, out, opts.attach,
                                     real_time_factor=opts.real_time_factor,
                                     trial_timeout=opts.trial_timeout, progress=not opts.no_progress,
                                     duration=opts.duration, conditions=conditions))


if __name__ == '__main__':
    raise SystemExit(main())
