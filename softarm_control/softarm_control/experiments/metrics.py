"""Experiment metrics computed from a recorded bag — one code path for live runs and ``report``.

The runner publishes its progress on ``experiment/events`` (``std_msgs/String``, one JSON
object per event: ``experiment``, ``session``, ``trial_start``, ``trial_end``, ``return_start``,
``return_end``, ``end``), which the recorder writes into the bag beside ``arm/state``,
``arm/reference`` and the actions' feedback. :func:`load_run` reads all of it back;
:func:`summarize` turns it into ``summary.json``'s content, for every experiment. A bag recorded without the runner (e.g. ``ros2 bag record`` on the
hardware while goals were sent by hand) is split into trials by the ``arm/shape`` action's
status topic instead (:func:`trials_from_action_status`).

Definitions (the paper names the quantities but not the windows):

- steady-state error of a shape trial, per segment: mean of κ_meas − κ_goal over the last
  ``steady_window`` seconds of the trial (the goal is held ``hold`` s after the controller
  reports success), 1/m;
- RMS tracking error of a sine condition, per segment: sqrt(mean((κ_meas − κ_ref)²)) over the
  condition, with κ_ref the sine reference of the experiment (not the controller's plan);
- positioning (Fig. 27), per trial: the distance from the end effector (the ``arm/move_to_point``
  result's ``reached``) to the goal point and from its surface to the ball's, the verdict of
  :func:`~softarm_control.experiments.positioning.judge`, the time to reach (the trial's
  events, sim and wall), the plans (the goal's ``arm/move_to_point`` feedback); the
  steady-state error is the final curvature minus the last plan, per segment, 1/m.
"""
from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from softarm_control.bag import BagError, BagReadReport, bag_summary, read_messages
from softarm_control.experiments.definitions import (ExperimentSpec, PositioningTarget, SineCondition,
                                                     paper_reference)
from softarm_control.experiments.positioning import PAPER as POSITIONING_PAPER
from softarm_control.experiments.positioning import Verdict, judge

EVENTS_TOPIC = '/experiment/events'
STATE_TOPIC = '/arm/state'
REFERENCE_TOPIC = '/arm/reference'
STATUS_TOPIC = '/arm/shape/_action/status'
MOVE_FEEDBACK_TOPIC = '/arm/move_to_point/_action/feedback'


@dataclass
class Series:
    """Time series of curvature: ``t`` (M,) header stamps, s; ``kappa`` (M, N) 1/m.

    Trials are cut by the header stamps (the graph's clock: sim time in simulation), not by
    receive times, which lag by however long a busy recorder takes to take a message.
    ``session`` (M,) numbers the graph bring-ups: a simulator's clock restarts with each, which
    shows as a stamp going back (see :func:`sessions_of`).
    """

    t: np.ndarray
    kappa: np.ndarray
    session: np.ndarray
    lengths: np.ndarray | None = None
    """Last seen arc lengths per segment (m), if the messages carried them."""
    gamma: np.ndarray | None = None
    """(M,) sagittal plane angle of each sample, rad (``arm/state``'s ``gamma``)."""

    def _select(self, m: np.ndarray) -> Series:
        return Series(self.t[m], self.kappa[m], self.session[m], self.lengths,
                      None if self.gamma is None else self.gamma[m])

    def window(self, t0: float, t1: float, session: int = 0) -> Series:
        """Samples of ``session`` stamped in ``[t0, t1]`` (s)."""
        return self._select((self.t >= t0) & (self.t <= t1) & (self.session == session))

    def since(self, t0: float) -> Series:
        """Samples stamped at or after ``t0`` (s)."""
        return self._select(self.t >= t0)

    def at(self, t: float) -> np.ndarray | None:
        """The sample nearest ``t`` (None when empty)."""
        if self.t.size == 0:
            return None
        return self.kappa[int(np.argmin(np.abs(self.t - t)))]


def sessions_of(stamps: Sequence[float], reset: float = 1.0) -> np.ndarray:
    """Session number of each stamp of a stream in arrival order: +1 whenever the clock restarts.

    :param stamps: header stamps in the order received (one topic: DDS keeps its order), s.
    :param reset: a stamp more than this far behind the stream's latest starts a new session, s.
    """
    out = np.zeros(len(stamps), dtype=int)
    top, k = -math.inf, 0
    for i, t in enumerate(stamps):
        if t < top - reset:
            k += 1
            top = t
        top = max(top, t)
        out[i] = k
    return out


@dataclass
class Trial:
    """One trial as recorded: its window, goal, outcome and data."""

    index: int
    label: str
    goal: np.ndarray
    active: np.ndarray
    t0: float
    """Start, graph time (sim time in simulation; the header stamps' clock), s."""
    t1: float
    """End, graph time, s."""
    success: bool
    reason: str
    session: int = 0
    """Graph bring-up the trial ran in (see :func:`sessions_of`)."""
    result: dict[str, Any] = field(default_factory=dict)
    condition: SineCondition | None = None
    measured: Series | None = None
    reference: Series | None = None
    wall: tuple[float, float] = (math.nan, math.nan)
    """Wall-clock time of the trial's start and end events, s."""
    target: PositioningTarget | None = None
    """Positioning: the goal of the trial."""
    plans: list[np.ndarray] = field(default_factory=list)
    """Positioning: the curvature planned at each iteration (the goal's feedback), 1/m."""
    plan_times: list[float] = field(default_factory=list)
    """Positioning: when each plan was recorded (the recorder's clock, graph time), s."""
    verdict: Verdict | None = None
    """Positioning: distances and success by the paper's rule (None: no result recorded)."""


@dataclass
class Run:
    """A recorded experiment run."""

    spec: ExperimentSpec | None
    meta: dict[str, Any]
    trials: list[Trial]
    events: list[dict[str, Any]]
    measured: Series
    reference: Series
    source: str
    """``events`` (recorded by softarm_experiment) or ``action_status`` (split afterwards)."""
    bag_read: BagReadReport | None = None
    """What the bag held as read (truncated or not, bytes cut, messages per topic)."""
    metadata_message_count: int | None = None
    """``metadata.yaml``'s message count (as of the writer's last flush), if it has one."""


def _stamp(msg, log_time_ns: int) -> float:
    st = msg.header.stamp
    t = st.sec + 1e-9 * st.nanosec
    return t if t > 0 else log_time_ns * 1e-9


def _series(rows: list[tuple[float, float, list[float], float]], lengths) -> Series:
    """Rows ``(stamp, receive time, kappa, gamma)`` → :class:`Series` ordered by (session, stamp)."""
    if not rows:
        return Series(np.zeros(0), np.zeros((0, 0)), np.zeros(0, dtype=int), lengths, np.zeros(0))
    n = max(len(r[2]) for r in rows)
    rows = [r for r in rows if len(r[2]) == n]
    rows.sort(key=lambda r: r[1])  # arrival order
    sess = sessions_of([r[0] for r in rows])
    order = np.lexsort((np.array([r[0] for r in rows]), sess))
    t = np.array([rows[i][0] for i in order])
    return Series(t, np.array([rows[i][2] for i in order], dtype=float), sess[order], lengths,
                  np.array([rows[i][3] for i in order], dtype=float))


def load_run(bagdir: str | Path) -> Run:
    """Read a bag into a :class:`Run` (trials, series, spec).

    :raises softarm_control.bag.BagError: if the bag cannot be read.
    :raises ValueError: if it holds no ``arm/state`` at all.
    """
    events: list[dict[str, Any]] = []
    meas: list[tuple[float, list[float]]] = []
    ref: list[tuple[float, list[float]]] = []
    status: list[tuple[float, Any]] = []
    plans: dict[str, list[np.ndarray]] = {}
    lengths = None
    bag_read = BagReadReport()
    for m in read_messages(bagdir, topics=[EVENTS_TOPIC, STATE_TOPIC, REFERENCE_TOPIC, STATUS_TOPIC,
                                           MOVE_FEEDBACK_TOPIC], report=bag_read):
        if m.topic == EVENTS_TOPIC:
            try:
                ev = json.loads(m.msg.data)
            except ValueError:
                continue
            ev['_log'] = m.log_time_ns * 1e-9
            events.append(ev)
        elif m.topic == STATE_TOPIC:
            if getattr(m.msg, 'valid', True) and len(m.msg.curvature):
                meas.append((_stamp(m.msg, m.log_time_ns), m.log_time_ns * 1e-9, list(m.msg.curvature),
                             float(m.msg.gamma)))
                if len(m.msg.length):
                    lengths = np.asarray(m.msg.length, dtype=float)
        elif m.topic == REFERENCE_TOPIC:
            if len(m.msg.curvature):
                ref.append((_stamp(m.msg, m.log_time_ns), m.log_time_ns * 1e-9, list(m.msg.curvature),
                            float(m.msg.gamma)))
        elif m.topic == STATUS_TOPIC:
            status.append((m.log_time_ns * 1e-9, m.msg))
        elif m.topic == MOVE_FEEDBACK_TOPIC:
            plan = np.asarray(m.msg.feedback.curvature_plan, dtype=float)
            if plan.size:
                plans.setdefault(bytes(m.msg.goal_id.uuid).hex(), []).append((m.log_time_ns * 1e-9, plan))
    measured, reference = _series(meas, lengths), _series(ref, None)
    if measured.t.size == 0:
        raise ValueError(f'{bagdir}: no valid arm/state messages: nothing to analyse')
    exp_ev = next((e for e in events if e.get('event') == 'experiment'), None)
    if exp_ev is not None:
        spec = ExperimentSpec.from_dict(exp_ev['spec'])
        trials = _trials_from_events(events, spec)
        source = 'events'
        meta = {k: v for k, v in exp_ev.items() if k not in ('spec', 'event')}
    else:
        spec, meta, source = None, {}, 'action_status'
        trials = trials_from_action_status(status, reference)
    for tr in trials:
        tr.measured = measured.window(tr.t0, tr.t1, tr.session)
        tr.reference = reference.window(tr.t0, tr.t1, tr.session)
        got = plans.get(tr.result.get('goal_id', ''), [])
        tr.plans = [p for _, p in got]
        tr.plan_times = [t for t, _ in got]
        if tr.target is not None:
            _judge_positioning(tr, spec)
    try:
        meta_count = int(bag_summary(bagdir)['message_count'])
    except (BagError, OSError, KeyError, TypeError, ValueError):
        meta_count = None          # a bare .mcap file, or no usable metadata.yaml
    return Run(spec, meta, trials, events, measured, reference, source, bag_read, meta_count)


def _trials_from_events(events: list[dict[str, Any]], spec: ExperimentSpec) -> list[Trial]:
    events = sorted(events, key=lambda e: e['_log'])
    for e, k in zip(events, sessions_of([e.get('t', 0.0) for e in events])):
        e['_session'] = int(k)
    starts = {e['trial']: e for e in events if e.get('event') == 'trial_start'}
    ends = {e['trial']: e for e in events if e.get('event') == 'trial_end'}
    last = max(events, key=lambda e: e['_log'])
    trials = []
    for i in sorted(starts):
        s = starts[i]
        e = ends.get(i)
        cond = SineCondition(**s['condition']) if s.get('condition') else None
        end = e or last
        target = spec.positioning_targets[i] if spec.kind == 'positioning' and i < len(spec.positioning_targets) \
            else None
        trials.append(Trial(
            index=i, label=s.get('label', ''), goal=np.asarray(s.get('goal', []), dtype=float),
            active=np.asarray(s.get('active', []), dtype=bool), t0=float(s['t']),
            t1=float((e or last)['t']) if (e or last)['_session'] == s['_session'] else math.inf,
            session=s['_session'],
            success=bool(e and e.get('success')),
            reason=(e.get('reason', '') if e else 'interrupted: no trial_end recorded'),
            result=(e.get('result') or {}) if e else {}, condition=cond,
            wall=(float(s.get('wall', math.nan)), float(end.get('wall', math.nan))), target=target))
    return trials


def _judge_positioning(trial: Trial, spec: ExperimentSpec) -> None:
    """Set a positioning trial's verdict and success from its recorded ``arm/move_to_point`` result."""
    r = trial.result
    if 'reached' not in r:
        trial.success = False
        return
    m = spec.meta
    trial.verdict = judge(r['reached'], trial.target.target, trial.target.ball_center, m['ball_radius'],
                          m['effector_radius'], bool(r.get('success')), m['contact_tolerance'],
                          m['position_tolerance'])
    trial.success = trial.verdict.success


def trials_from_action_status(status: Sequence[tuple[float, Any]], reference: Series,
                              min_goal_norm: float = 0.5) -> list[Trial]:
    """Split a bag without ``experiment/events`` into trials by ``arm/shape`` goals.

    A trial is one goal from its first EXECUTING status to its terminal status; the status
    messages' ``goal_info.stamp`` (the server's clock) and the time of the terminal status
    (its receive time, only used to order) bound it. Its goal is the controller's last
    ``arm/reference`` in the window (the plan ends at κ_f). Goals with ‖κ_f‖ <
    ``min_goal_norm`` (returns to hanging straight) are not trials.
    """
    first: dict[bytes, float] = {}
    final: dict[bytes, int] = {}
    order: list[bytes] = []
    for _, msg in status:
        for st in msg.status_list:
            gid = bytes(st.goal_info.goal_id.uuid)
            if gid not in first:
                first[gid] = st.goal_info.stamp.sec + 1e-9 * st.goal_info.stamp.nanosec
                order.append(gid)
            if st.status in (4, 5, 6) and gid not in final:
                final[gid] = st.status
    trials = []
    starts = [first[g] for g in order]
    for k, gid in enumerate(order):
        if gid not in final:
            continue
        t0 = starts[k]
        t1 = starts[k + 1] if k + 1 < len(order) else (float(reference.t.max()) if reference.t.size else t0)
        # up to just before the next goal starts: its plan's first sample is not this goal's
        win = reference.window(t0, t1 - 1e-3, int(reference.session[-1]) if reference.t.size else 0)
        if win.t.size == 0:
            continue
        goal = win.kappa[-1]
        if np.linalg.norm(goal) < min_goal_norm:
            continue
        code = final[gid]
        trials.append(Trial(index=len(trials), label='', goal=goal, active=np.abs(goal) > 0, t0=t0, t1=t1,
                            success=code == 4, reason={4: 'succeeded', 5: 'canceled', 6: 'aborted'}[code]))
    return trials


# ------------------------------------------------------------------------------------ metrics

def steady_state_error(trial: Trial, window: float) -> np.ndarray | None:
    """Mean κ_meas − κ_goal per segment over the trial's last ``window`` s (None: no data).

    The window is ``[t_end − window, t_end]`` in the measurements' own (header) time, with
    ``t_end`` the trial's end or its last measurement if that is earlier.
    """
    if trial.measured is None or trial.measured.t.size == 0:
        return None
    # the window ends at the trial's end or at the last measurement, whichever is first: a
    # measurement arrives some latency after its stamp, so the last one can be older than t1
    t_end = min(trial.t1, float(trial.measured.t.max()))
    w = trial.measured.since(t_end - window)
    if w.t.size == 0 or w.kappa.shape[1] != trial.goal.size:
        return None
    return (w.kappa - trial.goal).mean(axis=0)


def rms_tracking_error(trial: Trial) -> np.ndarray | None:
    """RMS of κ_meas − κ_ref per segment over a sine condition (None: no data)."""
    if trial.condition is None or trial.measured is None or trial.measured.t.size == 0:
        return None
    c = trial.condition
    t_rel = trial.measured.t - trial.t0
    n = trial.measured.kappa.shape[1]
    ref = np.zeros((t_rel.size, n))
    ref[:, c.segment] = c.reference(t_rel)
    return np.sqrt(((trial.measured.kappa - ref) ** 2).mean(axis=0))


def _paper_for(run: Run) -> tuple[str | None, dict[str, Any] | None]:
    name = run.spec.name if run.spec else None
    refs = paper_reference()
    if name in refs:
        return name, refs[name]
    if run.spec is None and run.trials:  # hand-recorded bag: recognise the paper's goals
        for key in ('s_shape', 'c_shape'):
            g = np.asarray(refs[key]['goal_kappa'], dtype=float)
            if all(t.goal.size == 4 and np.allclose(t.goal[1:], g, atol=0.3) for t in run.trials):
                return key, refs[key]
    return name, None


def _clean(x):
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, np.ndarray):
        return [_clean(v) for v in x.tolist()]
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, np.floating):
        return _clean(float(x))
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def summarize(run: Run, wall_time_s: float | None = None) -> dict[str, Any]:
    """``summary.json``'s content for a run (fields of ARCHITECTURE.md's experiments contract).

    Per-segment lists hold all N segments, base first (index 0 = the paper's segment 1);
    ``active_segments`` names the controlled ones (1-based, as the paper).
    """
    spec = run.spec
    if spec is not None and spec.kind == 'positioning':
        return _summarize_positioning(run, wall_time_s)
    window = spec.steady_window if spec else 1.0
    name, paper = _paper_for(run)
    trials_out = []
    errs, rmss = [], []
    for tr in run.trials:
        d: dict[str, Any] = {'index': tr.index, 'label': tr.label, 'success': tr.success,
                             'reason': tr.reason, 'goal': tr.goal, 'active': tr.active,
                             't_start': tr.t0, 't_end': tr.t1, 'duration_s': tr.t1 - tr.t0,
                             'samples': int(tr.measured.t.size if tr.measured else 0)}
        if tr.result:
            d['controller_result'] = tr.result
        if tr.condition is not None:
            d['condition'] = dict(tr.condition.__dict__, label=tr.condition.label)
            rms = rms_tracking_error(tr)
            d['rms_tracking_error'] = rms
            if rms is not None and tr.success:
                rmss.append((tr.condition.label, rms))
        else:
            sse = steady_state_error(tr, window)
            d['steady_state_error'] = sse
            if sse is not None and tr.success:
                errs.append(sse)
        trials_out.append(d)
    out = _common(run, name, trials_out, wall_time_s)
    if run.trials and run.trials[0].active.size:
        out['active_segments'] = [i + 1 for i, a in enumerate(run.trials[0].active) if a]
    if errs:
        e = np.array(errs)
        out['steady_state_error_mean'] = e.mean(axis=0)
        out['steady_state_error_std'] = e.std(axis=0, ddof=1) if len(errs) > 1 else np.zeros(e.shape[1])
        out['steady_state_window_s'] = window
    else:  # contract keys are always present; null when no trial gives one (or for sine tracking)
        out['steady_state_error_mean'] = None
        out['steady_state_error_std'] = None
    if rmss:
        by: dict[str, list[np.ndarray]] = {}
        for label, r in rmss:
            by.setdefault(label, []).append(r)
        out['rms_tracking_error'] = {k: np.mean(v, axis=0) for k, v in by.items()}
        out['rms_tracking_error_mean'] = np.mean([r for _, r in rmss], axis=0)
    if paper is not None:
        out['paper'] = paper
    return _clean(out)


def _common(run: Run, name: str | None, trials_out: list[dict[str, Any]],
            wall_time_s: float | None) -> dict[str, Any]:
    """The keys every experiment's summary has, and the run's and the spec's options."""
    end = next((e for e in run.events if e.get('event') == 'end'), None)
    walls = [e['wall'] for e in run.events if 'wall' in e]
    out: dict[str, Any] = {
        'experiment': name or 'unknown',
        'source': run.source,
        'trials': trials_out,
        'n_trials': len(run.trials),
        'n_succeeded': sum(t.success for t in run.trials),
        'sim_time_s': end['sim_time_s'] if end and 'sim_time_s' in end
                      else float(sum(t.t1 - t.t0 for t in run.trials)),
        'wall_time_s': wall_time_s if wall_time_s is not None else ((max(walls) - min(walls)) if walls else None),
        'interrupted': any(e.get('event') == 'end' and e.get('interrupted') for e in run.events)
                       or (run.source == 'events' and not any(e.get('event') == 'end' for e in run.events)),
    }
    if run.bag_read is not None:   # the counts as read: a truncated bag's metadata.yaml is behind
        out['bag_contents'] = dict(run.bag_read.as_dict(),
                                   metadata_message_count=run.metadata_message_count)
    out.update({k: v for k, v in run.meta.items() if k not in out})
    if run.spec is not None:  # options of the experiment (e.g. sine tracking's condition_duration_s)
        out.update({k: v for k, v in run.spec.meta.items() if k not in out})
    return out


def time_to_contact(trial: Trial, radius: float, effector_radius: float, contact_tolerance: float) -> float:
    """Graph time from the goal to the first ``arm/state`` whose end effector (Algorithm 4 on
    the measured curvature, in the measured plane) touches the ball (surface within
    ``contact_tolerance``), s; NaN when it never does or nothing was recorded."""
    from softarm.arm import ArmSpec
    from softarm.kinematics import planar_endpoints_batch, planar_to_base

    m, tgt = trial.measured, trial.target
    if m is None or tgt is None or m.t.size == 0 or m.gamma is None:
        return math.nan
    lengths = m.lengths if m.lengths is not None else np.asarray(ArmSpec.default().total_lengths)
    tips = planar_endpoints_batch(m.kappa, lengths)[:, -1]
    pts = np.array([planar_to_base(tp, g) for tp, g in zip(tips, m.gamma)])
    surface = np.linalg.norm(pts - np.asarray(tgt.ball_center), axis=1) - radius - effector_radius
    hit = np.flatnonzero(surface <= contact_tolerance)
    return float(m.t[hit[0]] - trial.t0) if hit.size else math.nan


def _summarize_positioning(run: Run, wall_time_s: float | None) -> dict[str, Any]:
    """``summary.json`` of the positioning experiment: per trial the distances, the verdict and
    the time to reach; medians over the trials; final curvature minus last plan."""
    trials_out = []
    for tr in run.trials:
        v, r, tgt = tr.verdict, tr.result, tr.target
        trials_out.append({
            'index': tr.index, 'label': tr.label, 'target': list(tgt.target) if tgt else None,
            'ball_center': list(tgt.ball_center) if tgt else None, 'offset': list(tgt.offset) if tgt else None,
            'success': tr.success, 'reason': tr.reason,
            'distance': v.distance if v else math.nan,
            'surface_distance': v.surface_distance if v else math.nan,
            'iterations': int(r.get('iterations', 0)),
            # the time of the action: from the goal sent to its result (the trial's events)
            'sim_time_s': tr.t1 - tr.t0 if 'goal_id' in r else math.nan,
            'time_to_contact_s': time_to_contact(tr, run.spec.meta['ball_radius'], run.spec.meta['effector_radius'],
                                                 run.spec.meta['contact_tolerance'])
            if run.spec is not None and 'ball_radius' in run.spec.meta else math.nan,
            'wall_time_s': tr.wall[1] - tr.wall[0] if 'goal_id' in r else math.nan,
            'curvature_final': list(r.get('curvature', [])), 'plans': [p.tolist() for p in tr.plans],
            't_start': tr.t0, 't_end': tr.t1, 'samples': int(tr.measured.t.size if tr.measured else 0)})
    out = _common(run, 'positioning', trials_out, wall_time_s)
    n = len(run.trials)
    d = np.array([t['distance'] for t in trials_out], dtype=float)
    fin = d[np.isfinite(d)]
    times = np.array([t['sim_time_s'] for t in trials_out if t['success']], dtype=float)
    contact = np.array([t['time_to_contact_s'] for t in trials_out], dtype=float)
    contact = contact[np.isfinite(contact)]
    err = [np.asarray(t['curvature_final']) - np.asarray(t['plans'][-1])
           for t in trials_out if t['plans'] and t['curvature_final']]
    out.update({
        'success_rate': out['n_succeeded'] / max(1, n),
        # ended with the effector on the ball, anywhere (the paper's looser "made contact")
        'n_contact': int(sum(tr.verdict is not None and tr.verdict.touching for tr in run.trials)),
        'paper': POSITIONING_PAPER,
        'distance_median': float(np.median(fin)) if fin.size else math.nan,
        'distance_max': float(np.max(fin)) if fin.size else math.nan,
        'time_to_reach_median_s': float(np.median(times)) if times.size else math.nan,
        'time_to_reach_p95_s': float(np.percentile(times, 95)) if times.size else math.nan,
        # from the goal to the first measured touch of the ball, graph time, s
        'time_to_contact_median_s': float(np.median(contact)) if contact.size else math.nan,
        'time_to_contact_p95_s': float(np.percentile(contact, 95)) if contact.size else math.nan,
        # the shape controller's final error against the last plan, per segment, 1/m
        'steady_state_error_mean': np.mean(err, axis=0).tolist() if err else [],
        'steady_state_error_std': np.std(err, axis=0).tolist() if err else [],
        # the time of the actions (graph time), as the trials' own
        'sim_time_s': float(np.nansum([t['sim_time_s'] for t in trials_out])),
    })
    return _clean(out)
