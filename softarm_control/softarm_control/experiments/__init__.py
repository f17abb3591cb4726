"""The paper's experiments (Secs. 6.1.1, 6.2–6.3): what they are, how they run, what they measured.

- :mod:`~softarm_control.experiments.definitions` — the experiments as data (goals, sine
  references, positioning targets), no ROS;
- :mod:`~softarm_control.experiments.positioning` — the positioning experiment's geometry and
  verdict (targets, the ball, contact), no ROS;
- :mod:`~softarm_control.experiments.runner` — runs any of them on a graph through the
  commander and records one bag;
- :mod:`~softarm_control.experiments.metrics` — a bag → trials, series and ``summary.json``;
- :mod:`~softarm_control.experiments.plots` — the paper's figures from a bag;
- :mod:`~softarm_control.experiments.report` — ``summary.json``, ``trials.csv``, plots, table;
- :mod:`~softarm_control.experiments.pipe_insertion` — the pipe insertion (Sec. 6.1.1, Fig. 21):
  its runner on the pipe scene, metrics and plot from its bag;
- :mod:`~softarm_control.experiments.cli` — ``softarm_experiment`` (``main``).
"""
