"""Scene files (``softarm_sim/scenes/*.yaml``): which arm, which models, rates, noise, seed,
initial state and objects. A malformed scene is refused with the offending field named.

Layout (every key optional except ``name``; defaults in the dataclasses below)::

    name: hanging
    description: free text
    arm: default                 # 'default' (ArmSpec.default()), a path (relative to the scene
                                 #   file) to an ArmSpec YAML, or an inline ArmSpec mapping
    seed: 0                      # numpy Generator seed (noise, drop-outs)
    time:
      physics_rate: 1000.0       # Hz, fixed physics step = 1 / physics_rate
      real_time_factor: 1.0      # sim seconds per wall second; 0 = as fast as possible
      state_rate: 50.0           # Hz, cylinders/state, stage/state, /diagnostics every 1 s
      actuation_rate: 0.0        # Hz of the Jrk loops + pneumatics (multirate); 0 = physics_rate
    cylinders: {speed_limit: 0.043, gain: 40.0, command_timeout: 1.0, timeout_action: hold}
    pneumatics: {mode: dynamic, dead_volume: 1.0e-5, line_length: 1.5, line_diameter: 0.002}
    actuation: {bistable: false, snap_up_fill: 4.4e-5, snap_down_fill: 2.8e-5, passive_segments: []}
    mechanics: {mode: dynamic, gravity: 9.80665, damping_time: 0.1, points_per_segment: 4}
    stage: {max_speed: 1.0, max_acceleration: 2.0, initial_angle: 0.0, min_angle: -3.14159, max_angle: 3.14159}
                                 # rad; stage/rotate goals outside [min_angle, max_angle] are refused
                                 #   (default -pi, pi, as rotary_stage's)
    mocap: {rate: 120.0, noise: 0.0002, latency: 0.0, dropout: 0.0, twist: []}
    initial: {cylinders: 0.0}    # scalar or one per cylinder, m from fully retracted
    objects:
      - {type: sphere, center: [0.1, 0.0, 0.38], radius: 0.02}
    pipe:                        # the pipe scene (softarm_sim.models.pipe); absent = no pipe
      inside_diameter: 0.05      # m
      entry_depth: 0.54          # the mouth on the stage axis, m below arm_base at stage position 0
      segments: [{curvature: 15.2, length: 0.103, plane: 0.0}]   # 1/m, m, rad (optional start: [x, y, z])
    rod: {friction: 0.3}         # softarm_sim.models.pipe.RodParams (the passive arm in the pipe)
    linear_stage: {max_speed: 0.02, max_acceleration: 0.1, initial_position: 0.0, min_position: 0.0,
                   max_position: 0.45}   # m, m/s, m/s^2: stage/translate goals outside are refused

``pneumatics.mode``: ``static`` | ``dynamic``; ``mechanics.mode``: ``kinematic`` (no gravity,
no dynamics; forces ``gravity: 0``) | ``quasi_static`` | ``dynamic``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Mapping

import yaml

from softarm.arm import ArmSpec, ArmSpecError
from softarm_ros.paths import search_path
from softarm_sim.models.jrk_loop import ACTUATOR_SPEED

__all__ = ['SceneError', 'Scene', 'load_scene', 'scene_names', 'scene_path', 'TimeConfig',
           'CylinderConfig', 'PneumaticConfig', 'ActuationConfig', 'MechanicsConfig',
           'StageConfig', 'LinearStageConfig', 'MocapConfig', 'InitialConfig', 'ObjectConfig']


class SceneError(ValueError):
    """A scene is invalid; :attr:`field` names the offending entry (dotted path)."""

    def __init__(self, field_: str, reason: str):
        self.field = field_
        super().__init__(f'scene field {field_!r}: {reason}')


@dataclass(frozen=True)
class TimeConfig:
    physics_rate: float = 1000.0
    real_time_factor: float = 1.0
    state_rate: float = 50.0
    actuation_rate: float = 0.0


@dataclass(frozen=True)
class CylinderConfig:
    speed_limit: float = ACTUATOR_SPEED
    gain: float = 40.0
    command_timeout: float = 1.0
    timeout_action: str = 'hold'


@dataclass(frozen=True)
class PneumaticConfig:
    mode: str = 'dynamic'
    dead_volume: float = 10e-6
    line_length: float = 1.5
    line_diameter: float = 0.002
    channel_rest_volume: float = 0.6e-6


@dataclass(frozen=True)
class ActuationConfig:
    bistable: bool = False
    snap_up_fill: float = 44e-6
    snap_down_fill: float = 28e-6
    passive_segments: tuple = ()


@dataclass(frozen=True)
class MechanicsConfig:
    mode: str = 'quasi_static'
    gravity: float = 9.80665
    damping_time: float = 0.1
    points_per_segment: int = 4


@dataclass(frozen=True)
class StageConfig:
    max_speed: float = 1.0
    max_acceleration: float = 2.0
    initial_angle: float = 0.0
    min_angle: float = -math.pi
    max_angle: float = math.pi


@dataclass(frozen=True)
class LinearStageConfig:
    max_speed: float = 0.02
    max_acceleration: float = 0.1
    initial_position: float = 0.0
    min_position: float = 0.0
    max_position: float = 0.45


@dataclass(frozen=True)
class MocapConfig:
    rate: float = 120.0
    noise: float = 0.0002
    latency: float = 0.0
    dropout: float = 0.0
    twist: tuple = ()


@dataclass(frozen=True)
class InitialConfig:
    cylinders: Any = 0.0


@dataclass(frozen=True)
class ObjectConfig:
    type: str = 'sphere'
    center: tuple = (0.0, 0.0, 0.0)
    radius: float = 0.02
    stiffness: float = 2000.0
    damping: float = 5.0
    effector_radius: float = 0.01


@dataclass(frozen=True)
class Scene:
    name: str
    arm: ArmSpec
    description: str = ''
    seed: int = 0
    time: TimeConfig = field(default_factory=TimeConfig)
    cylinders: CylinderConfig = field(default_factory=CylinderConfig)
    pneumatics: PneumaticConfig = field(default_factory=PneumaticConfig)
    actuation: ActuationConfig = field(default_factory=ActuationConfig)
    mechanics: MechanicsConfig = field(default_factory=MechanicsConfig)
    stage: StageConfig = field(default_factory=StageConfig)
    mocap: MocapConfig = field(default_factory=MocapConfig)
    initial: InitialConfig = field(default_factory=InitialConfig)
    objects: tuple = ()
    pipe: Any = None                 #: softarm_sim.models.pipe.Pipe, or None (no pipe)
    rod: Any = None                  #: softarm_sim.models.pipe.RodParams of the pipe scene
    linear_stage: LinearStageConfig = field(default_factory=LinearStageConfig)

    def with_(self, **changes) -> 'Scene':
        """A copy with top-level fields replaced (e.g. ``seed``)."""
        return replace(self, **changes)


_ENUMS = {('cylinders', 'timeout_action'): ('hold', 'off'),
          ('pneumatics', 'mode'): ('static', 'dynamic'),
          ('mechanics', 'mode'): ('kinematic', 'quasi_static', 'dynamic'),
          ('objects', 'type'): ('sphere',)}
_POSITIVE = {('time', 'physics_rate'), ('time', 'state_rate'), ('cylinders', 'speed_limit'),
             ('cylinders', 'gain'), ('cylinders', 'command_timeout'), ('pneumatics', 'line_length'),
             ('pneumatics', 'line_diameter'), ('pneumatics', 'channel_rest_volume'),
             ('stage', 'max_speed'), ('stage', 'max_acceleration'), ('mocap', 'rate'),
             ('objects', 'radius'), ('objects', 'stiffness'), ('mechanics', 'points_per_segment'),
             ('linear_stage', 'max_speed'), ('linear_stage', 'max_acceleration')}
_NONNEG = {('time', 'real_time_factor'), ('time', 'actuation_rate'), ('pneumatics', 'dead_volume'), ('mechanics', 'gravity'),
           ('mechanics', 'damping_time'), ('mocap', 'noise'), ('mocap', 'latency'),
           ('actuation', 'snap_up_fill'), ('actuation', 'snap_down_fill'), ('objects', 'damping'),
           ('objects', 'effector_radius')}


def _section(cls, raw: Any, where: str, section: str):
    if raw is None:
        return cls()
    if not isinstance(raw, Mapping):
        raise SceneError(where, f'must be a mapping, got {type(raw).__name__}')
    known = {f.name: f for f in fields(cls)}
    out = {}
    for key, value in raw.items():
        path = f'{where}.{key}'
        if key not in known:
            raise SceneError(path, f'unknown field (known: {sorted(known)})')
        default = getattr(cls(), key)
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise SceneError(path, f'must be true or false, got {value!r}')
        elif isinstance(default, int):
            if isinstance(value, bool) or not isinstance(value, int):
                raise SceneError(path, f'must be an integer, got {value!r}')
        elif isinstance(default, float):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise SceneError(path, f'must be a finite number, got {value!r}')
            value = float(value)
        elif isinstance(default, str):
            if not isinstance(value, str):
                raise SceneError(path, f'must be a string, got {value!r}')
        elif isinstance(default, tuple):
            if not isinstance(value, (list, tuple)):
                raise SceneError(path, f'must be a list, got {value!r}')
            try:
                value = tuple(int(v) if key == 'passive_segments' else float(v) for v in value)
            except (TypeError, ValueError) as exc:
                raise SceneError(path, f'must be a list of numbers, got {value!r}') from exc
            if not all(math.isfinite(v) for v in value):
                raise SceneError(path, f'must be finite, got {value!r}')
        if (section, key) in _ENUMS and value not in _ENUMS[(section, key)]:
            raise SceneError(path, f'must be one of {_ENUMS[(section, key)]}, got {value!r}')
        if (section, key) in _POSITIVE and not value > 0:
            raise SceneError(path, f'must be > 0, got {value!r}')
        if (section, key) in _NONNEG and not value >= 0:
            raise SceneError(path, f'must be >= 0, got {value!r}')
        out[key] = value
    return cls(**out)


def _arm(raw: Any, base: Path | None) -> ArmSpec:
    try:
        if raw is None or raw == 'default':
            return ArmSpec.default()
        if isinstance(raw, str):
            path = Path(raw)
            if not path.is_absolute() and base is not None:
                path = base / path
            return ArmSpec.from_yaml(path)
        if isinstance(raw, Mapping):
            return ArmSpec.from_dict(raw)
    except ArmSpecError as exc:
        raise SceneError(f'arm.{exc.field}', str(exc)) from exc
    except OSError as exc:
        raise SceneError('arm', f'cannot read arm file: {exc}') from exc
    raise SceneError('arm', f"must be 'default', a file path or a mapping, got {raw!r}")


_TOP = {'name', 'description', 'arm', 'seed', 'time', 'cylinders', 'pneumatics', 'actuation',
        'mechanics', 'stage', 'mocap', 'initial', 'objects', 'pipe', 'rod', 'linear_stage'}


def parse_scene(raw: Any, base: Path | None = None) -> Scene:
    """Validate a scene mapping (as loaded from YAML). :raises SceneError: naming the field."""
    if not isinstance(raw, Mapping):
        raise SceneError('<root>', f'must be a mapping, got {type(raw).__name__}')
    for key in raw:
        if key not in _TOP:
            raise SceneError(str(key), f'unknown field (known: {sorted(_TOP)})')
    name = raw.get('name')
    if not isinstance(name, str) or not name:
        raise SceneError('name', f'must be a non-empty string, got {name!r}')
    seed = raw.get('seed', 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SceneError('seed', f'must be an integer >= 0, got {seed!r}')
    arm = _arm(raw.get('arm'), base)
    objs_raw = raw.get('objects') or []
    if not isinstance(objs_raw, list):
        raise SceneError('objects', f'must be a list, got {objs_raw!r}')
    objects = []
    for i, o in enumerate(objs_raw):
        obj = _section(ObjectConfig, o, f'objects[{i}]', 'objects')
        if len(obj.center) != 3:
            raise SceneError(f'objects[{i}].center', f'must have 3 entries, got {len(obj.center)}')
        objects.append(obj)
    init = raw.get('initial') or {}
    if not isinstance(init, Mapping) or set(init) - {'cylinders'}:
        raise SceneError('initial', "must be a mapping with key 'cylinders'")
    cyl0 = init.get('cylinders', 0.0)
    vals = cyl0 if isinstance(cyl0, list) else [cyl0]
    if isinstance(cyl0, list) and len(cyl0) != arm.n_channels:
        raise SceneError('initial.cylinders', f'must be a number or {arm.n_channels} numbers, got {len(cyl0)}')
    for v in vals:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0.0 <= v <= arm.cylinder_stroke):
            raise SceneError('initial.cylinders', f'must be within [0, {arm.cylinder_stroke}] m, got {v!r}')
    scene = Scene(
        name=name, arm=arm, description=str(raw.get('description', '')), seed=seed,
        time=_section(TimeConfig, raw.get('time'), 'time', 'time'),
        cylinders=_section(CylinderConfig, raw.get('cylinders'), 'cylinders', 'cylinders'),
        pneumatics=_section(PneumaticConfig, raw.get('pneumatics'), 'pneumatics', 'pneumatics'),
        actuation=_section(ActuationConfig, raw.get('actuation'), 'actuation', 'actuation'),
        mechanics=_section(MechanicsConfig, raw.get('mechanics'), 'mechanics', 'mechanics'),
        stage=_section(StageConfig, raw.get('stage'), 'stage', 'stage'),
        mocap=_section(MocapConfig, raw.get('mocap'), 'mocap', 'mocap'),
        initial=InitialConfig(cylinders=[float(v) for v in cyl0] if isinstance(cyl0, list) else float(cyl0)),
        objects=tuple(objects),
        linear_stage=_section(LinearStageConfig, raw.get('linear_stage'), 'linear_stage', 'linear_stage'))
    if raw.get('pipe') is not None or raw.get('rod') is not None:
        scene = replace(scene, **_pipe(raw, scene))
    if not scene.stage.min_angle < scene.stage.max_angle:
        raise SceneError('stage.min_angle', f'must be below stage.max_angle ({scene.stage.max_angle}), '
                                            f'got {scene.stage.min_angle!r}')
    if scene.mocap.dropout >= 1.0 or scene.mocap.dropout < 0.0:
        raise SceneError('mocap.dropout', f'must be in [0, 1), got {scene.mocap.dropout!r}')
    if scene.actuation.snap_down_fill > scene.actuation.snap_up_fill:
        raise SceneError('actuation.snap_down_fill', 'must not exceed snap_up_fill')
    for s in scene.actuation.passive_segments:
        if not 0 <= s < arm.n_segments:
            raise SceneError('actuation.passive_segments', f'segment {s} out of range 0..{arm.n_segments - 1}')
    if scene.objects and scene.mechanics.mode != 'dynamic':
        raise SceneError('objects', "contact objects need mechanics.mode: dynamic")
    ar = scene.time.actuation_rate
    if ar and (ar > scene.time.physics_rate or abs(scene.time.physics_rate / ar - round(scene.time.physics_rate / ar)) > 1e-9):
        raise SceneError('time.actuation_rate', f'must divide physics_rate ({scene.time.physics_rate}), got {ar!r}')
    if scene.time.physics_rate < scene.mocap.rate:
        raise SceneError('time.physics_rate', f'must be >= mocap.rate ({scene.mocap.rate})')
    return scene


def _pipe(raw: Mapping, scene: Scene) -> dict:
    """The pipe scene's ``pipe`` and ``rod``, checked against the arm (the pipe model's refusals
    become :class:`SceneError` naming ``pipe.<field>`` or ``rod.<field>``)."""
    from softarm_sim.models.pipe import PipeArm, PipeError, pipe_from_dict, rod_params_from_dict

    if raw.get('pipe') is None:
        raise SceneError('pipe', "missing: a scene with 'rod' needs its pipe")
    ls = scene.linear_stage
    if not ls.min_position < ls.max_position:
        raise SceneError('linear_stage.min_position', f'must be below linear_stage.max_position '
                                                      f'({ls.max_position}), got {ls.min_position!r}')
    if not ls.min_position <= ls.initial_position <= ls.max_position:
        raise SceneError('linear_stage.initial_position', f'must be within [min_position, max_position], '
                                                          f'got {ls.initial_position!r}')
    try:
        pipe = pipe_from_dict(raw['pipe'])
        rod = rod_params_from_dict(raw.get('rod'))
        PipeArm(scene.arm, pipe, rod, max_depth=ls.max_position, initial_depth=ls.initial_position)
    except PipeError as exc:
        where = exc.field if exc.field.startswith('rod') else f'pipe.{exc.field}'
        raise SceneError(where, str(exc)) from exc
    return {'pipe': pipe, 'rod': rod}


def _scene_dirs() -> list[Path]:
    """``share/softarm_sim/scenes`` installed, then the source tree's (a scene added since the build)."""
    return search_path('softarm_sim', 'scenes')


def scene_names() -> list[str]:
    """Names of the shipped scenes."""
    names = set()
    for d in _scene_dirs():
        names |= {p.stem for p in d.glob('*.yaml')}
    return sorted(names)


def scene_path(name_or_path: str) -> Path:
    """Resolve a scene name (``hanging``) or a file path. :raises SceneError: if not found."""
    p = Path(name_or_path)
    if p.suffix in ('.yaml', '.yml') or p.is_file():
        if not p.is_file():
            raise SceneError('scene', f'no scene file {p}')
        return p
    for d in _scene_dirs():
        cand = d / f'{name_or_path}.yaml'
        if cand.is_file():
            return cand
    raise SceneError('scene', f'unknown scene {name_or_path!r} (have {scene_names()})')


def load_scene(name_or_path: str) -> Scene:
    """Load and validate a scene by name or path. :raises SceneError: naming the field."""
    path = scene_path(name_or_path)
    try:
        raw = yaml.safe_load(path.read_text(encoding='utf-8'))
    except yaml.YAMLError as exc:
        raise SceneError('<file>', f'{path}: not valid YAML: {exc}') from exc
    return parse_scene(raw, base=path.parent)
