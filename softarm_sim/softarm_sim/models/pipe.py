"""The pipe scene (paper Sec. 6.1.1, Figs. 20-21): the passive arm pushed through a bent pipe.

ROS-free. What the scene needs and no more:

* :class:`Pipe` — PCC tube segments (:class:`PipeSegment`: centreline curvature, arc length, the
  plane it bends in) of one inside diameter, fixed in the ``stage`` frame: ``arm_base`` at
  stage position 0 and angle 0 (+z down the stage axis, with gravity). The pipe's mouth is on
  the stage axis at ``entry_depth`` with its tangent along +z; each segment starts where the
  previous one ends, tangent-continuous. Its centreline is :func:`softarm.arc.bend_arc` /
  :func:`~softarm.arc.bend_rotation` (the one PCC arc kernel), sampled every ``sample_step``.
* :class:`PipeArm` — the passive, tapered arm of :class:`~softarm.arm.ArmSpec` as a discrete
  elastic rod: ``n_nodes`` nodes on its backbone, each with the arm's outer radius there (the
  segments' base diameters, linear in between and with the same taper past the last), mass
  spread along the length, bending stiffness EI = Kₙ·Lₙ from
  :func:`softarm.statics.segment_stiffness` (the rotational stiffness Kₙ of a segment bent
  uniformly over Lₙ is EI/Lₙ), a stiff axial spring (``axial_stiffness`` EA: the arm barely
  stretches under the insertion force) and no torsional compliance (the arm spins as a whole
  with the rotary stage). Nodes 0 and 1 are clamped to the base (position and tangent), which
  the linear stage moves along +z and the rotary stage spins about +z.
* Contact: each node's backbone point against the wall at the nearest centreline point (a
  penalty ``contact_stiffness`` on the penetration ``|d| + r - R``), with regularised Coulomb
  friction ``-μ N v/√(|v|² + v_ε²)`` on the slip velocity of the arm's surface at the contact
  (the node's velocity plus the spin's ``ψ̇ r t × n``, in the wall's tangent plane). The
  friction coefficient ``friction`` defaults to :data:`TALC_ON_PLASTIC`.
* The load cell: :attr:`PipeArm.axial_force`, the axial (+z) sum of the contact forces on the arm
  with its sign flipped, N: what the stage pushes with beyond the arm's weight (a load cell tared
  with the arm hanging free reads it).

Integration: damped dynamics with mass scaling (dynamic relaxation), a fixed step, semi-implicit
Euler. The insertion is quasi-static (12 mm/s: the arm's inertia forces are below 1e-4 N), so the
inertial mass is ``mass_scale`` times the real one, which lets the step be ~1 ms with the stiff
axial and contact springs; gravity uses the real mass. Damping acts on the velocity across each
node's tangent, on the speed along it relative to the base's, and on the edges' stretch rate: an
arm sliding along its own backbone at the base's speed (following the pipe) is not damped, so the
damping adds no drag to the insertion force. :meth:`PipeArm.energy` and the friction work let tests check that
nothing but friction and damping takes energy out.

The arm's state inside an opaque pipe is not seen by the motion capture: the model's ground truth
(:meth:`PipeArm.truth`: node positions, the tip's arc coordinate along the pipe, exit) is what the
simulator publishes for the experiment.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from softarm.arc import bend_arc, bend_rotation
from softarm.arm import ArmSpec
from softarm.statics import GRAVITY, segment_stiffness

__all__ = ['TALC_ON_PLASTIC', 'PipeError', 'PipeSegment', 'Pipe', 'RodParams', 'PipeArm',
           'PipeTruth', 'pipe_from_dict', 'rod_params_from_dict', 'rigid_chain_stiffness']

#: Friction coefficient of talc-dusted silicone on a plastic pipe. Clean silicone rubber on smooth
#: plastic grips (μ of order 1 and above); talc is a dry lamellar lubricant that brings
#: powdered elastomer contacts down to a few tenths. The paper measured none; 0.3 is taken in
#: the middle of that range, and the docs report the insertion force at 0.15 and 0.6 as well.
TALC_ON_PLASTIC = 0.3


class PipeError(ValueError):
    """A pipe or rod description is invalid; :attr:`field` names the offending entry."""

    def __init__(self, field_: str, reason: str):
        self.field = field_
        super().__init__(f'pipe field {field_!r}: {reason}')


@dataclass(frozen=True)
class PipeSegment:
    """One constant-curvature piece of the pipe's centreline.

    :ivar curvature: centreline curvature κ, 1/m (≥ 0).
    :ivar length: centreline arc length, m (> 0).
    :ivar plane: direction the segment bends toward, about its start tangent, from the start
        frame's x axis, rad (the frame is carried along the pipe by each bend's rotation; at
        the mouth it is the stage frame's x, y).
    :ivar start: optional (3,) point where the segment must start, m in the stage frame: a scene
        that states it is checked to join the previous segment's end.
    """

    curvature: float
    length: float
    plane: float = 0.0
    start: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class Pipe:
    """A tube of PCC segments; see the module docstring.

    :ivar inside_diameter: m. :ivar entry_depth: the mouth on the stage axis, z in the stage frame, m.
    :ivar segments: base (mouth) to exit. :ivar sample_step: centreline sampling, m.
    """

    inside_diameter: float
    entry_depth: float
    segments: tuple[PipeSegment, ...]
    sample_step: float = 0.002
    points: np.ndarray = field(init=False, repr=False, compare=False)    #: (M, 3) centreline, m
    tangents: np.ndarray = field(init=False, repr=False, compare=False)  #: (M, 3) unit tangents
    arclength: np.ndarray = field(init=False, repr=False, compare=False)  #: (M,) s from the mouth, m

    join_tolerance = 1e-3   #: m: a stated segment start farther than this from the previous end is refused

    def __post_init__(self) -> None:
        d = self.inside_diameter
        if not (math.isfinite(d) and d > 0.0):
            raise PipeError('inside_diameter', f'must be a finite number > 0, got {d!r}')
        if not math.isfinite(self.entry_depth):
            raise PipeError('entry_depth', f'must be finite, got {self.entry_depth!r}')
        if not self.segments:
            raise PipeError('segments', 'must hold at least one segment')
        if not (math.isfinite(self.sample_step) and 0.0 < self.sample_step <= 0.01):
            raise PipeError('sample_step', f'must be in (0, 0.01] m, got {self.sample_step!r}')
        p = np.array([0.0, 0.0, self.entry_depth])
        rot = np.eye(3)
        pts, tans, arcs, s0 = [p.copy()], [rot[:, 2].copy()], [0.0], 0.0
        for i, seg in enumerate(self.segments):
            k, L = float(seg.curvature), float(seg.length)
            if not (math.isfinite(k) and k >= 0.0):
                raise PipeError(f'segments[{i}].curvature', f'must be a finite number >= 0, got {k!r}')
            if k * 0.5 * d >= 1.0:
                raise PipeError(f'segments[{i}].curvature',
                                f'{k} 1/m bends tighter than the pipe radius {0.5 * d} m: the wall folds on itself')
            if not (math.isfinite(L) and L > 0.0):
                raise PipeError(f'segments[{i}].length', f'must be a finite number > 0, got {L!r}')
            if seg.start is not None:
                gap = float(np.linalg.norm(np.asarray(seg.start, dtype=float) - p))
                if not gap <= self.join_tolerance:
                    raise PipeError(f'segments[{i}].start',
                                    f'{list(seg.start)} is {gap:.4g} m from the end of the previous segment '
                                    f'{p.round(6).tolist()}: the pipe segments do not join')
            n = max(1, int(math.ceil(L / self.sample_step)))
            s = np.linspace(0.0, L, n + 1)[1:]
            ux, uy = k * s * math.cos(seg.plane), k * s * math.sin(seg.plane)
            local = np.stack(bend_arc(ux, uy, s), axis=1)                     # (n, 3) in the start frame
            pts.extend(p + local @ rot.T)
            r_end = np.array(bend_rotation(ux, uy))                            # (3, 3, n)
            tans.extend((rot @ r_end[:, 2, :]).T)
            arcs.extend(s0 + s)
            p = pts[-1].copy()
            rot = rot @ np.array(bend_rotation(k * L * math.cos(seg.plane), k * L * math.sin(seg.plane)),
                                 dtype=float)
            s0 += L
        for name, val in (('points', np.array(pts)), ('tangents', np.array(tans)), ('arclength', np.array(arcs))):
            val.setflags(write=False)
            object.__setattr__(self, name, val)

    @property
    def radius(self) -> float:
        """Inside radius, m."""
        return 0.5 * self.inside_diameter

    @property
    def length(self) -> float:
        """Centreline length, mouth to exit, m."""
        return float(self.arclength[-1])

    @property
    def exit_point(self) -> np.ndarray:
        return self.points[-1]

    def nearest(self, x: np.ndarray, hint: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """For points ``x`` (K, 3), m: the arc coordinate ``s`` (K,) of the nearest centreline point
        (below 0 before the mouth, above :attr:`length` past the exit, along the end tangents),
        the offset ``d`` (K, 3) across the centreline tangent there, that tangent (K, 3) and the
        sample index (K,).

        :param hint: (K,) sample indices from the last call: only a window around each is searched
            (points move far less than the window per step); a point whose best sample is on the
            window's edge is searched over the whole centreline.
        """
        if hint is None:
            j = self._argmin(x, np.arange(len(self.points))[None, :].repeat(len(x), 0))
        else:
            w = np.clip(hint[:, None] + _WINDOW, 0, len(self.points) - 1)
            k = self._argmin(x, w)
            j = w[np.arange(len(x)), k]
            edge = ((k == 0) & (j > 0)) | ((k == _WINDOW.size - 1) & (j < len(self.points) - 1))
            if np.any(edge):
                j[edge] = self.nearest(x[edge])[3]
        rel = x - self.points[j]
        t = self.tangents[j]
        along = np.einsum('ki,ki->k', rel, t)
        d = rel - along[:, None] * t
        return self.arclength[j] + along, d, t, j

    def _argmin(self, x: np.ndarray, idx: np.ndarray) -> np.ndarray:
        diff = x[:, None, :] - self.points[idx]
        return np.argmin(np.einsum('kmi,kmi->km', diff, diff), axis=1)


#: sample offsets searched around the last nearest sample (±8 samples)
_WINDOW = np.arange(-8, 9)


def pipe_from_dict(raw: Mapping[str, Any]) -> Pipe:
    """A :class:`Pipe` from a scene's ``pipe`` mapping (``inside_diameter``, ``entry_depth``,
    ``segments: [{curvature, length, plane, start}]``, optional ``sample_step``).

    :raises PipeError: naming the missing, unknown or bad field.
    """
    if not isinstance(raw, Mapping):
        raise PipeError('pipe', f'must be a mapping, got {type(raw).__name__}')
    known = {'inside_diameter', 'entry_depth', 'segments', 'sample_step'}
    for k in raw:
        if k not in known:
            raise PipeError(str(k), f'unknown field (known: {sorted(known)})')
    for k in ('inside_diameter', 'entry_depth', 'segments'):
        if k not in raw:
            raise PipeError(k, 'missing')
    segs = raw['segments']
    if not isinstance(segs, Sequence) or isinstance(segs, str):
        raise PipeError('segments', f'must be a list, got {type(segs).__name__}')
    out = []
    for i, s in enumerate(segs):
        if not isinstance(s, Mapping):
            raise PipeError(f'segments[{i}]', f'must be a mapping, got {type(s).__name__}')
        bad = set(s) - {'curvature', 'length', 'plane', 'start'}
        if bad:
            raise PipeError(f'segments[{i}].{sorted(bad)[0]}', 'unknown field')
        try:
            start = None if s.get('start') is None else tuple(float(v) for v in s['start'])
            if start is not None and len(start) != 3:
                raise ValueError
            out.append(PipeSegment(float(s['curvature']), float(s['length']), float(s.get('plane', 0.0)), start))
        except KeyError as e:
            raise PipeError(f'segments[{i}].{e.args[0]}', 'missing') from None
        except (TypeError, ValueError):
            raise PipeError(f'segments[{i}]', f'needs numbers (start: 3 of them), got {dict(s)!r}') from None
    try:
        return Pipe(float(raw['inside_diameter']), float(raw['entry_depth']), tuple(out),
                    float(raw.get('sample_step', 0.002)))
    except (TypeError, ValueError) as e:
        if isinstance(e, PipeError):
            raise
        raise PipeError('pipe', f'needs numbers: {e}') from None


@dataclass(frozen=True)
class RodParams:
    """The rod and contact model's numbers (SI).

    :ivar n_nodes: backbone nodes (≥ 4), base to tip.
    :ivar friction: Coulomb coefficient μ, arm surface on the pipe wall.
    :ivar contact_stiffness: wall penalty per node, N/m.
    :ivar axial_stiffness: EA, N (a stiff spring: the elastomer arm does not buckle axially in
        the pipe; the model is not for its axial strain).
    :ivar slip_regularisation: v_ε, m/s: friction is ``μN`` for slip much faster than this.
    :ivar mass_scale: inertial mass / real mass (dynamic relaxation; gravity uses the real mass).
    :ivar damping_time: time constant of the transverse and stretch damping, s.
    :ivar dt: integration step, s.
    :ivar gravity: (3,) m/s² in the stage frame (+z down the stage axis).
    :ivar rigid_chain: 0 = the soft arm; > 0 = a chain of rigid links of the arm's segments with
        free joints, each link this many times as stiff (:func:`rigid_chain_stiffness`; the
        confinement comparison of Sec. 6.1, which needs a smaller ``dt``).
    """

    n_nodes: int = 41
    friction: float = TALC_ON_PLASTIC
    contact_stiffness: float = 2.0e4
    axial_stiffness: float = 500.0
    slip_regularisation: float = 1.0e-3
    mass_scale: float = 50.0
    damping_time: float = 0.05
    dt: float = 2.0e-3
    gravity: tuple[float, float, float] = (0.0, 0.0, GRAVITY)
    rigid_chain: float = 0.0

    def __post_init__(self) -> None:
        if isinstance(self.n_nodes, bool) or not isinstance(self.n_nodes, int) or self.n_nodes < 4:
            raise PipeError('rod.n_nodes', f'must be an integer >= 4, got {self.n_nodes!r}')
        if not (math.isfinite(self.friction) and self.friction >= 0.0):
            raise PipeError('rod.friction', f'must be a finite number >= 0, got {self.friction!r}')
        for name in ('contact_stiffness', 'axial_stiffness', 'slip_regularisation', 'mass_scale',
                     'damping_time', 'dt'):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise PipeError(f'rod.{name}', f'must be a finite number > 0, got {v!r}')
        if not (math.isfinite(self.rigid_chain) and self.rigid_chain >= 0.0):
            raise PipeError('rod.rigid_chain', f'must be a finite number >= 0, got {self.rigid_chain!r}')
        g = np.asarray(self.gravity, dtype=float)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise PipeError('rod.gravity', f'must be 3 finite numbers, got {self.gravity!r}')


def rod_params_from_dict(raw: Mapping[str, Any] | None) -> RodParams:
    """:class:`RodParams` from a scene's ``rod`` mapping; :raises PipeError: on an unknown key."""
    raw = dict(raw or {})
    known = set(RodParams.__dataclass_fields__)
    for k in raw:
        if k not in known:
            raise PipeError(f'rod.{k}', f'unknown field (known: {sorted(known)})')
    if 'gravity' in raw:
        raw['gravity'] = tuple(float(v) for v in raw['gravity'])
    try:
        return RodParams(**{k: (int(v) if k == 'n_nodes' else float(v)) if k != 'gravity' else v
                            for k, v in raw.items()})
    except (TypeError, ValueError) as e:
        if isinstance(e, PipeError):
            raise
        raise PipeError('rod', f'needs numbers: {e}') from None


def rigid_chain_stiffness(spec: ArmSpec, s_nodes: np.ndarray, factor: float = 1000.0) -> np.ndarray:
    """Bending stiffness EI (N·m²) per node for a chain of rigid links of the arm's segments.

    Each segment's nodes get ``factor`` × its EI (stiff enough to stay straight at the insertion
    forces) and the node nearest each joint between two segments gets none (a free joint).

    :param s_nodes: (n,) arc coordinate of each node from the base, m.
    """
    ei = factor * _segment_ei(spec, s_nodes)
    joints = np.cumsum(spec.total_lengths)[:-1]
    for j in joints:
        ei[int(np.argmin(np.abs(s_nodes - j)))] = 0.0
    return ei


def _segment_ei(spec: ArmSpec, s_nodes: np.ndarray) -> np.ndarray:
    ei_seg = segment_stiffness(spec) * np.asarray(spec.lengths)      # K·L, N·m²
    seg = np.searchsorted(np.cumsum(spec.total_lengths), s_nodes, side='right')
    return ei_seg[np.minimum(seg, spec.n_segments - 1)]


@dataclass(frozen=True)
class PipeTruth:
    """The model's ground truth at one instant (stage frame, SI).

    :ivar nodes: (n, 3) backbone, m. :ivar tip_arc: the tip's arc coordinate along the pipe, m
        (< 0 before the mouth). :ivar exited: the tip has passed the exit.
    :ivar axial_force: load cell, N. :ivar contact_nodes: nodes touching the wall.
    :ivar max_penetration: m. :ivar entered: some node is past the mouth.
    """

    nodes: np.ndarray
    tip_arc: float
    exited: bool
    entered: bool
    axial_force: float
    contact_nodes: int
    max_penetration: float


class PipeArm:
    """The passive arm in the pipe, stepped with a fixed step; see the module docstring.

    :param spec: the arm. :param pipe: the pipe. :param params: the rod's numbers.
    :param bending_stiffness: optional (n_nodes,) EI per node, N·m²; default the arm's (or the
        rigid chain's, ``params.rigid_chain``).
    :param max_depth: the deepest base position the scene drives to (the linear stage's
        travel), m: the part of the arm that then passes the mouth must fit the pipe.
    :param initial_depth: the base's depth at the start, m; the arm starts straight along +z.
    :raises PipeError: when the pipe is narrower than the part of the arm that would enter it,
        its mouth is not below the base, or the straight arm at ``initial_depth`` is not clear of
        the wall.
    """

    def __init__(self, spec: ArmSpec, pipe: Pipe, params: RodParams = RodParams(),
                 bending_stiffness: np.ndarray | None = None, max_depth: float = 0.4,
                 initial_depth: float = 0.0):
        self.spec, self.pipe, self.p = spec, pipe, params
        n = params.n_nodes
        length = spec.total_length
        if not pipe.entry_depth > initial_depth + length / (n - 1):
            raise PipeError('entry_depth', f'{pipe.entry_depth} m: the mouth must be below the arm\'s base clamp '
                                           f'(at {initial_depth} m and one node spacing)')
        self.s = np.linspace(0.0, length, n)                    # arc coordinate from the base, m
        self.h = length / (n - 1)                               # rest edge length, m
        starts = np.concatenate([[0.0], np.cumsum(spec.total_lengths)[:-1]])
        d = np.asarray(spec.outer_diameters, dtype=float)
        slope = (d[-1] - d[-2]) / (starts[-1] - starts[-2]) if spec.n_segments > 1 else 0.0
        d_tip = d[-1] + slope * (length - starts[-1])
        self.radius = 0.5 * np.interp(self.s, np.append(starts, length), np.append(d, d_tip))  # m
        entering = self.s + max_depth >= pipe.entry_depth
        widest = float(2.0 * self.radius[entering].max()) if np.any(entering) else 0.0
        if widest >= pipe.inside_diameter:
            raise PipeError('inside_diameter', f'{pipe.inside_diameter} m does not pass the arm, whose outer '
                                               f'diameter reaches {widest:.4g} m on the part that enters at '
                                               f'{max_depth} m depth: the arm cannot enter the pipe')
        seg_mass = np.asarray(spec.masses) / np.asarray(spec.total_lengths)     # kg/m
        seg = np.minimum(np.searchsorted(np.cumsum(spec.total_lengths), self.s, side='right'), spec.n_segments - 1)
        w = np.full(n, self.h)
        w[[0, -1]] *= 0.5
        self.mass = seg_mass[seg] * w                            # kg per node
        if bending_stiffness is not None:
            self.ei = np.asarray(bending_stiffness, float)
        elif params.rigid_chain > 0.0:
            self.ei = rigid_chain_stiffness(spec, self.s, params.rigid_chain)
        else:
            self.ei = _segment_ei(spec, self.s)
        if self.ei.shape != (n,) or not np.all(np.isfinite(self.ei)) or np.any(self.ei < 0):
            raise PipeError('bending_stiffness', f'must be {n} finite numbers >= 0')
        self.m_inertial = params.mass_scale * self.mass
        self.g = np.asarray(params.gravity, dtype=float)
        self.ka = params.axial_stiffness / self.h                # N/m per edge
        self.kb = self.ei / self.h                               # N·m per unit (1 - cos) at each node
        # damping: time constant damping_time on each node's own (scaled) mass
        self.c_t = self.m_inertial / params.damping_time
        self.c_a = 0.5 * (self.m_inertial[:-1] + self.m_inertial[1:]) / params.damping_time
        # explicit step limit 2/ω of the stiffest node (two axial springs either side, the wall,
        # the bending springs of its three hinges)
        k_node = 4.0 * self.ka + params.contact_stiffness + 16.0 * self.kb / self.h ** 2
        self.dt_limit = float(np.min(2.0 * np.sqrt(self.m_inertial / k_node)))   # s
        if params.dt > self.dt_limit:
            raise PipeError('rod.dt', f'{params.dt} s exceeds the stable step {self.dt_limit:.3g} s of this rod '
                                      '(lower dt, or raise mass_scale)')
        self.x = np.zeros((n, 3))
        self.x[:, 2] = self.s + initial_depth
        self.v = np.zeros((n, 3))
        self.t = 0.0
        self.depth = float(initial_depth)   # base along +z, m
        self.angle = 0.0              # base about +z, rad
        self.spin_rate = 0.0          # rad/s
        self.friction_work = 0.0      # J, ≤ 0: work of friction on the arm so far
        self.damping_work = 0.0       # J, ≤ 0
        self._contact = np.zeros((n, 3))
        self._normal = np.zeros(n)
        self._pen = np.zeros(n)
        self._near: np.ndarray | None = None   # nearest centreline sample per node
        self._tangent = np.tile([0.0, 0.0, 1.0], (n, 1))
        self._base_speed = 0.0        # m/s along +z
        self._fric_power = self._damp_power = 0.0
        self._tip_arc = float(self.x[-1, 2] - pipe.entry_depth)
        self._contact_forces(self.x, self.v)
        if self._pen.max() > 0.0:
            j = int(np.argmax(self._pen))
            raise PipeError('entry_depth', f'the straight arm at initial_depth {initial_depth} m cuts the wall by '
                                           f'{1e3 * self._pen[j]:.3g} mm at node {j}: start it clear of the pipe')

    # -- the model -------------------------------------------------------------------------
    def _internal(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Elastic (stretch, bend) and damping forces on each node, N (n, 3)."""
        e = np.diff(x, axis=0)
        l = np.linalg.norm(e, axis=1)
        t = e / l[:, None]
        f = np.zeros_like(x)
        # stretch spring + stretch-rate damping along each edge
        dv = np.diff(v, axis=0)
        fe = (self.ka * (l - self.h) + self.c_a * np.einsum('ij,ij->i', dv, t))[:, None] * t
        f[:-1] += fe
        f[1:] -= fe
        # bend: E_i = kb_i (1 - t_{i-1}·t_i) at interior node i
        ta, tb = t[:-1], t[1:]
        la, lb = l[:-1, None], l[1:, None]
        cos = np.einsum('ij,ij->i', ta, tb)[:, None]
        kb = self.kb[1:-1, None]
        ga = -kb * (tb - cos * ta) / la        # dE/de_a
        gb = -kb * (ta - cos * tb) / lb        # dE/de_b
        # e_a = x_i - x_{i-1}, e_b = x_{i+1} - x_i; force = -grad
        f[:-2] += ga
        f[1:-1] -= ga
        f[1:-1] += gb
        f[2:] -= gb
        # damping of the velocity across each node's tangent
        tn = np.empty_like(x)
        tn[0], tn[-1] = t[0], t[-1]
        tn[1:-1] = ta + tb
        tn /= np.linalg.norm(tn, axis=1)[:, None]
        vt = np.einsum('ij,ij->i', v, tn)
        vperp = v - vt[:, None] * tn
        # and of the speed along the backbone relative to the base's: an inextensible arm sliding
        # along a fixed path moves every node at the base's speed, so this is zero there, and it
        # damps the arm's lowest axial mode, which the stretch-rate damping barely reaches
        dvt = vt - self._base_speed
        f -= self.c_t[:, None] * (vperp + dvt[:, None] * tn)
        self._tangent = tn
        self._damp_power = -float(np.sum(self.c_t * (np.einsum('ij,ij->i', vperp, vperp) + dvt * vt))) - float(
            np.sum(self.c_a * np.einsum('ij,ij->i', dv, t) ** 2))
        return f

    def _contact_forces(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Wall normal + friction force on each node, N (n, 3); stores what :meth:`truth` reports.

        Inside the bore a node touches the wall (normal across the centreline); within its radius
        before the mouth or past the exit it touches the pipe's rim, the circle at that end
        (normal from the rim point nearest to it): the two agree at the end, so a node entering
        or leaving the pipe off its axis feels no jump in force.
        """
        p, pipe = self.p, self.pipe
        r_pipe, r = pipe.radius, self.radius
        s, d, ct, self._near = pipe.nearest(x, self._near)
        dist = np.sqrt(np.einsum('ij,ij->i', d, d))
        radial = d / np.maximum(dist, 1e-12)[:, None]                  # from the centreline outward
        n_out = radial.copy()                                          # toward the contact, unit
        pen = dist + r - r_pipe
        beyond = np.where(s < 0.0, -s, np.where(s > pipe.length, s - pipe.length, 0.0))  # axial, m
        rim = (beyond > 0.0) & (beyond < r)
        if np.any(rim):
            # vector from the node to the rim point nearest it: radial part (R - |d|), axial part
            sign = np.where(s[rim] < 0.0, 1.0, -1.0)[:, None]
            to_rim = (r_pipe - dist[rim])[:, None] * radial[rim] + sign * beyond[rim, None] * ct[rim]
            gap = np.hypot(r_pipe - dist[rim], beyond[rim])   # also where the node is on the axis
            n_out[rim] = to_rim / np.maximum(gap, 1e-12)[:, None]
            pen[rim] = r[rim] - gap
        inside = (beyond < r) & (pen > 0.0) & (dist < r_pipe + r)
        f = np.zeros_like(x)
        self._normal[:] = 0.0
        self._pen[:] = 0.0
        if np.any(inside):
            idx = np.flatnonzero(inside)
            n_out = n_out[idx]
            normal = p.contact_stiffness * pen[idx]
            spin = self.spin_rate * self.radius[idx, None] * np.cross(self._tangent[idx], n_out)
            slip = v[idx] + spin
            slip -= np.einsum('ij,ij->i', slip, n_out)[:, None] * n_out
            mag = np.sqrt(np.einsum('ij,ij->i', slip, slip) + p.slip_regularisation ** 2)
            # below v_ε friction acts as a viscous drag μN/v_ε; capped at what stops the slip in
            # one step (m/dt), so that the explicit step stays stable however large N is
            coef = np.minimum(p.friction * normal / mag, self.m_inertial[idx] / p.dt)
            fric = -coef[:, None] * slip
            f[idx] = -normal[:, None] * n_out + fric
            self._normal[idx] = normal
            self._pen[idx] = pen[idx]
            self._fric_power = float(np.sum(np.einsum('ij,ij->i', fric, slip)))
        else:
            self._fric_power = 0.0
        self._tip_arc = float(s[-1])
        self._contact = f
        return f

    def step(self, depth: float, angle: float) -> None:
        """Advance one step ``params.dt`` with the base at ``depth`` (m along +z) and ``angle``
        (rad about +z) at the step's end: the stages' positions, from their own models."""
        dt = self.p.dt
        base_v = (depth - self.depth) / dt
        self.spin_rate = (angle - self.angle) / dt
        self.depth, self.angle = float(depth), float(angle)
        self._base_speed = base_v
        x, v = self.x, self.v
        f = self._internal(x, v) + self._contact_forces(x, v) + self.mass[:, None] * self.g
        a = f / self.m_inertial[:, None]
        v += a * dt
        v[:2] = (0.0, 0.0, base_v)
        x += v * dt
        if not np.all(np.isfinite(x)):
            raise FloatingPointError(f'pipe arm diverged at t = {self.t:.3f} s (rod step {dt} s)')
        x[0] = (0.0, 0.0, depth)
        x[1] = (0.0, 0.0, depth + self.h)
        self.friction_work += self._fric_power * dt
        self.damping_work += self._damp_power * dt
        self.t += dt

    # -- outputs ---------------------------------------------------------------------------
    @property
    def axial_force(self) -> float:
        """The load cell: minus the axial (+z) sum of the contact forces on the arm, N (the
        insertion force the stage pushes with, beyond the arm's weight)."""
        return -float(np.sum(self._contact[:, 2]))

    def energy(self) -> float:
        """Elastic + contact + gravity (real mass) + kinetic (inertial mass) energy, J."""
        e = np.diff(self.x, axis=0)
        l = np.linalg.norm(e, axis=1)
        t = e / l[:, None]
        cos = np.einsum('ij,ij->i', t[:-1], t[1:])
        elastic = 0.5 * float(np.sum(self.ka * (l - self.h) ** 2)) + float(np.sum(self.kb[1:-1] * (1.0 - cos)))
        contact = 0.5 * self.p.contact_stiffness * float(np.sum(self._pen ** 2))
        grav = -float(np.sum(self.mass * (self.x @ self.g)))
        kin = 0.5 * float(np.sum(self.m_inertial * np.einsum('ij,ij->i', self.v, self.v)))
        return elastic + contact + grav + kin

    def truth(self) -> PipeTruth:
        """The ground truth the simulator publishes (the pipe is opaque to the motion capture)."""
        inside = self.pipe.nearest(self.x, self._near)[0]
        return PipeTruth(nodes=self.x.copy(), tip_arc=self._tip_arc,
                         exited=bool(self._tip_arc > self.pipe.length),
                         entered=bool(np.any((inside >= 0.0) & (inside <= self.pipe.length))),
                         axial_force=self.axial_force, contact_nodes=int(np.count_nonzero(self._normal)),
                         max_penetration=float(self._pen.max()))
