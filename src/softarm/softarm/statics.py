"""Statics of the hanging PCC arm under gravity: stiffness, actuation moment, equilibrium.

One implementation for the simulator's quasi-static and dynamic models (``softarm_sim``, which
builds its Lagrangian from :func:`mass_point_positions`) and the controller's feed-forward
(:func:`volumes_for_shape`). No rclpy; the symbolic model uses casadi (built on first use).

Coordinates
-----------
Each segment n has two bending DOFs, its **bend vector** ``q[2n:2n+2] = (θx, θy)`` in its base
frame: the arc bends by θ = |(θx, θy)| toward direction (θx, θy)/θ, no twist. θx is the sagittal
bend angle κL of ARCHITECTURE.md (positive turns the tangent from +z toward +x); θy bends out of
the sagittal plane toward +y. Each segment is L_P straight, the arc L, L_P straight
(L_P = ``passive_lengths`` / 2, eq. 16). ``arm_base``: +z along the straight arm, which hangs
with gravity along +z. The rotary stage only rotates everything about z, so the statics are
computed in the stage-rotated frame.

Each arc is :func:`softarm.arc.bend_arc` and :func:`softarm.arc.bend_rotation`, the PCC arc of the
kinematics written for a bend vector: even functions of θ², so every expression and its
derivatives (which casadi forms for the Hessian and the dynamics) are exact and smooth through
θ = 0.

Mass model: each segment's mass spread uniformly along its whole length, lumped into
``points_per_segment`` points on the arc plus one at each passive part's midpoint.

Elasticity and actuation
------------------------
Segment n is a rotational spring of stiffness Kₙ (N·m/rad) on its bend vector. Kₙ follows beam
scaling Kₙ ∝ Dₙ⁴ / Lₙ from a single constant calibrated on Table 3 (:func:`segment_stiffness`).
The actuation map is the one of :mod:`softarm.actuation`, read as "a segment hanging alone, with
no distal load, bends by Table 2's θ": channel k alone with bend θₖ (its Table 2 angle)
therefore exerts the generalised moment τₖ = Kₙ θₖ + G_own,n(θₖ) along its bend direction, where
G_own,n is the segment's own-weight moment (:func:`actuation_moment`). With distal segments
attached, the extra gravity moment makes a loaded segment bend less (Table 3).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from softarm import actuation
from softarm.arc import backend_for, bend_arc, bend_rotation

if TYPE_CHECKING:  # pragma: no cover
    from softarm.arm import ArmSpec

__all__ = ['GRAVITY', 'K_TABLE3', 'ArmStatics', 'StaticsError', 'segment_stiffness',
           'mass_point_positions', 'actuation_moment', 'volumes_for_shape']

#: Standard gravity, m/s².
GRAVITY = 9.80665
#: Bending stiffness of the Table 3 segment (ArmSpec segment 1 of the default arm: 173 g,
#: L = 10.5 cm, D = 4.49 cm), N·m/rad. Least-squares fit of the loaded bend angles θ^M of
#: Table 3 (7 rows) with this module's model; re-derived by ``test_statics.py``.
K_TABLE3 = 0.03151
#: (D, L) of the segment K_TABLE3 belongs to, m.
_K_REF_GEOMETRY = (0.0449, 0.105)


class StaticsError(RuntimeError):
    """The equilibrium solver did not converge."""


def segment_stiffness(spec: 'ArmSpec') -> np.ndarray:
    """(N,) rotational bending stiffness per segment, N·m/rad: K_TABLE3 · (D/D₃)⁴ · (L₃/L)."""
    d_ref, l_ref = _K_REF_GEOMETRY
    d = np.asarray(spec.outer_diameters, dtype=float)
    return K_TABLE3 * (d / d_ref) ** 4 * (l_ref / np.asarray(spec.lengths, dtype=float))


def _matvec(r, v):
    return [r[i][0] * v[0] + r[i][1] * v[1] + r[i][2] * v[2] for i in range(3)]


def _matmul(a, b):
    return [[a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j] for j in range(3)] for i in range(3)]


def mass_point_layout(spec: 'ArmSpec', points_per_segment: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Where the lumped masses sit: ``(segment (P,), mass (P,))`` in the order of
    :func:`mass_point_positions` (per segment: proximal passive, arc points, distal passive)."""
    seg, mass = [], []
    for n in range(spec.n_segments):
        total = float(spec.lengths[n] + spec.passive_lengths[n])
        lp = 0.5 * float(spec.passive_lengths[n])
        m = float(spec.masses[n])
        parts = [m * lp / total] + [m * float(spec.lengths[n]) / total / points_per_segment] * \
            points_per_segment + [m * lp / total]
        seg += [n] * len(parts)
        mass += parts
    return np.array(seg), np.array(mass)


def mass_point_positions(spec: 'ArmSpec', q, points_per_segment: int = 4):
    """Positions of the lumped masses and of the segment ends for configuration ``q``.

    Works on numbers or casadi SX/MX (``q`` indexable, length 2N; the arcs' backend follows
    ``q[0]``).

    :param q: (2N,) bend vectors (θx, θy) per segment, rad.
    :return: ``(points, ends)``: lists of 3-tuples (x, y, z), m, in the stage-rotated ``arm_base``
        frame; ``points`` follows :func:`mass_point_layout`, ``ends[n]`` is the end of segment n
        (after its distal passive part, i.e. where the next segment's connector is).
    """
    xp = backend_for(q[0])
    pos = [0.0, 0.0, 0.0]
    rot = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    points, ends = [], []
    sig = [(j + 0.5) / points_per_segment for j in range(points_per_segment)]
    for n in range(spec.n_segments):
        ux, uy = q[2 * n], q[2 * n + 1]
        lp = 0.5 * float(spec.passive_lengths[n])
        length = float(spec.lengths[n])
        ez = [rot[0][2], rot[1][2], rot[2][2]]
        points.append(tuple(pos[i] + 0.5 * lp * ez[i] for i in range(3)))
        start = [pos[i] + lp * ez[i] for i in range(3)]
        for s in sig:      # the arc's point at fraction s: the arc of s·u over s·L
            local = _matvec(rot, bend_arc(s * ux, s * uy, s * length, xp))
            points.append(tuple(start[i] + local[i] for i in range(3)))
        local = _matvec(rot, bend_arc(ux, uy, length, xp))
        tip = [start[i] + local[i] for i in range(3)]
        rot = _matmul(rot, bend_rotation(ux, uy, xp))
        ez = [rot[0][2], rot[1][2], rot[2][2]]
        points.append(tuple(tip[i] + 0.5 * lp * ez[i] for i in range(3)))
        pos = [tip[i] + lp * ez[i] for i in range(3)]
        ends.append(tuple(pos))
    return points, ends


@dataclass(frozen=True)
class _Funcs:
    grad: object      # (q, m) -> dU/dq (2N,)
    pz: object        # q -> (P,) z of every lumped mass
    hess: object      # (q, m) -> d2U/dq2 (2N, 2N)
    ends: object      # q -> (N, 3)


@lru_cache(maxsize=8)
def _funcs(spec_key: tuple, points_per_segment: int) -> _Funcs:
    import casadi as ca
    from softarm.arm import ArmSpec

    spec = ArmSpec.from_dict(dict(spec_key))
    n2 = 2 * spec.n_segments
    q = ca.SX.sym('q', n2)
    seg, mass = mass_point_layout(spec, points_per_segment)
    m = ca.SX.sym('m', len(mass))
    points, ends = mass_point_positions(spec, q, points_per_segment)
    # potential per unit g: -sum m z (gravity along +z)
    u = 0
    for i, p in enumerate(points):
        u = u - m[i] * p[2]
    grad = ca.gradient(u, q)
    hess = ca.jacobian(grad, q)
    ends_m = ca.vertcat(*[ca.horzcat(*e) for e in ends])
    return _Funcs(grad=ca.Function('grad_u', [q, m], [grad]),
                  hess=ca.Function('hess_u', [q, m], [hess]),
                  ends=ca.Function('ends', [q], [ends_m]),
                  pz=ca.Function('pz', [q], [ca.vertcat(*[p[2] for p in points])]))


def _key(spec: 'ArmSpec') -> tuple:
    return tuple((k, tuple(v) if isinstance(v, list) else v) for k, v in sorted(spec.to_dict().items()))


class ArmStatics:
    """Gravity statics of one arm: potential gradient/Hessian, equilibrium, inverse statics.

    :param spec: the arm.
    :param gravity: magnitude of g along +z of ``arm_base``, m/s² (0 = no gravity).
    :param points_per_segment: lumped masses on each arc.
    """

    def __init__(self, spec: 'ArmSpec', gravity: float = GRAVITY, points_per_segment: int = 4):
        self.spec = spec
        self.gravity = float(gravity)
        self.points_per_segment = points_per_segment
        self.stiffness = segment_stiffness(spec)
        self._k2 = np.repeat(self.stiffness, 2)
        self._seg, self._mass = mass_point_layout(spec, points_per_segment)
        self._f = _funcs(_key(spec), points_per_segment)
        self._own_tables: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        # low-overhead evaluation of the end points (called at the mocap rate by the simulator)
        self._ends_buf, self._ends_eval = self._f.ends.buffer()
        self._ends_q = np.zeros(2 * spec.n_segments)
        self._ends_out = np.zeros(3 * spec.n_segments)
        self._ends_buf.set_arg(0, memoryview(self._ends_q))
        self._ends_buf.set_res(0, memoryview(self._ends_out))

    @property
    def point_masses(self) -> np.ndarray:
        """(P,) lumped masses, kg (see :func:`mass_point_layout`)."""
        return self._mass.copy()

    def gravity_force(self, q, masses=None) -> np.ndarray:
        """(2N,) ∂U_g/∂q, N·m: the gravity moment on each bend DOF (restoring toward hanging)."""
        m = self._mass if masses is None else masses
        return self.gravity * np.asarray(self._f.grad(np.asarray(q, float), m)).ravel()

    def gravity_hessian(self, q, masses=None) -> np.ndarray:
        """(2N, 2N) ∂²U_g/∂q², N·m/rad."""
        m = self._mass if masses is None else masses
        return self.gravity * np.asarray(self._f.hess(np.asarray(q, float), m))

    def segment_ends(self, q) -> np.ndarray:
        """(N, 3) end of each segment in the stage-rotated ``arm_base``, m."""
        self._ends_q[:] = q
        self._ends_eval()
        return self._ends_out.reshape(3, -1).T.copy()

    def equilibrium(self, tau, q0=None, masses=None, free=None, tol: float = 1e-10,
                    max_iter: int = 100) -> np.ndarray:
        """Bend vectors where elasticity, actuation and gravity balance: K q + ∂U_g/∂q = τ.

        Damped Newton on the total energy E = ½ qᵀKq − τᵀq + U_g(q), from ``q0`` (the branch of
        the hanging arm that starts there), with a backtracking line search on E.

        :param tau: (2N,) actuation moment (:meth:`actuation_moment`), N·m.
        :param q0: (2N,) initial guess (default: the straight hanging arm, so that the solution is
            the equilibrium reached by loading from rest).
        :param masses: (P,) lumped masses to use instead of the arm's (e.g. a test rig).
        :param free: (2N,) bool, DOFs to solve; the others stay at ``q0`` (e.g. a clamped base).
        :return: (2N,) q, rad.
        :raises StaticsError: when Newton does not converge.
        """
        tau = np.asarray(tau, dtype=float)
        k2 = self._k2
        if self.gravity == 0.0 and free is None:
            return tau / k2
        q = np.zeros_like(tau) if q0 is None else np.array(q0, dtype=float)
        mask = np.ones(q.shape, bool) if free is None else np.asarray(free, bool)
        m = self._mass if masses is None else np.asarray(masses, dtype=float)

        def energy(x):
            return 0.5 * float(np.sum(k2 * x * x)) - float(tau @ x) - self.gravity * float(
                np.sum(m * np.asarray(self._f.pz(x)).ravel()))

        e = energy(q)
        for _ in range(max_iter):
            r = (k2 * q + self.gravity_force(q, m) - tau)[mask]
            if np.max(np.abs(r), initial=0.0) < tol:
                return q
            h = (np.diag(k2) + self.gravity_hessian(q, m))[np.ix_(mask, mask)]
            try:
                step = np.linalg.solve(h, r)
            except np.linalg.LinAlgError:  # pragma: no cover - K is positive definite
                step = r / k2[mask]
            if float(step @ r) <= 0.0:  # not a descent direction (energy not convex here)
                step = r / k2[mask]
            alpha = 1.0
            while True:
                qn = q.copy()
                qn[mask] -= alpha * step
                en = energy(qn)
                if en <= e + 1e-14 or alpha < 1e-8:
                    break
                alpha *= 0.5
            q, e = qn, en
        raise StaticsError(f'equilibrium did not converge in {max_iter} iterations (residual {r})')

    def inverse(self, q) -> np.ndarray:
        """(2N,) actuation moment that holds configuration ``q``: K q + ∂U_g/∂q, N·m."""
        q = np.asarray(q, dtype=float)
        return self._k2 * q + self.gravity_force(q)

    # --- the actuation moment of a channel: its Table 2 angle as a hanging, unloaded segment --
    def _own_table(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """(θ grid, own-weight moment) of segment n hanging alone (sagittal plane)."""
        if n not in self._own_tables:
            theta = np.linspace(0.0, 2.5 * math.pi, 401)
            masses = np.where(self._seg == n, self._mass, 0.0)
            g = np.empty_like(theta)
            q = np.zeros(2 * self.spec.n_segments)
            for i, t in enumerate(theta):
                q[2 * n] = t
                g[i] = self.gravity_force(q, masses)[2 * n]
            self._own_tables[n] = (theta, g)
        return self._own_tables[n]

    def own_weight_moment(self, theta, n: int) -> np.ndarray:
        """Own-weight moment of segment n hanging alone at bend ``theta`` (rad, ≥ 0), N·m."""
        if self.gravity == 0.0:
            return np.zeros_like(np.asarray(theta, dtype=float))
        grid, g = self._own_table(n)
        return np.interp(np.asarray(theta, dtype=float), grid, g)

    def channel_moments(self, theta_channels) -> np.ndarray:
        """(N, 4) moment of each channel, N·m, from its (N, 4) Table 2 bend angle (rad)."""
        th = np.asarray(theta_channels, dtype=float)
        out = self.stiffness[:, None] * th
        if self.gravity != 0.0:
            for n in range(self.spec.n_segments):
                out[n] += self.own_weight_moment(th[n], n)
        return out

    def actuation_moment(self, volumes=None, theta_channels=None) -> np.ndarray:
        """(2N,) actuation moment of channel fills (N, 4) m³ (or of per-channel angles), N·m."""
        if theta_channels is None:
            theta_channels = actuation.segment_bend_angles(volumes, self.spec)
        tau = self.channel_moments(theta_channels) @ actuation.channel_directions(self.spec)
        return tau.reshape(-1)

    def channel_angle_for_moment(self, moment, n: int) -> np.ndarray:
        """Inverse of :meth:`channel_moments` for segment n: Table 2 angle giving ``moment``."""
        grid, g = self._own_table(n) if self.gravity != 0.0 else (np.linspace(0, 2.5 * math.pi, 401), None)
        tot = self.stiffness[n] * grid + (0.0 if g is None else g)
        return np.interp(np.asarray(moment, dtype=float), tot, grid, left=0.0)


def actuation_moment(volumes, spec: 'ArmSpec', gravity: float = GRAVITY) -> np.ndarray:
    """(2N,) actuation moment of (N, 4) channel fills, N·m (see :class:`ArmStatics`)."""
    return ArmStatics(spec, gravity).actuation_moment(volumes)


def volumes_for_shape(kappa, spec: 'ArmSpec', prefill=0.0, gravity: float = GRAVITY,
                      statics: ArmStatics | None = None) -> np.ndarray:
    """Channel fills that hold the hanging arm at sagittal curvatures ``kappa`` (feed-forward).

    Inverse statics: τ = K θ + ∂U_g/∂θ at θ = κL (sagittal plane), then per segment the agonist
    channel's Table 2 angle whose moment, minus the antagonist's at ``prefill``, is τ.

    :param kappa: (N,) 1/m. :param prefill: scalar or (N,) m³ held by every other channel.
    :return: (N, 4) fills, m³.
    """
    st = statics or ArmStatics(spec, gravity)
    n = spec.n_segments
    q = np.zeros(2 * n)
    q[0::2] = np.asarray(kappa, dtype=float) * np.asarray(spec.lengths, dtype=float)
    tau = st.inverse(q)[0::2]
    pre = np.broadcast_to(np.asarray(prefill, dtype=float), (n,))
    scale, ascale = actuation.fill_scale(spec), actuation.angle_scale(spec)
    th_pre = actuation.bend_angle_from_fill(pre, scale) * ascale
    m_pre = np.array([st.channel_moments(np.tile(th_pre[:, None], (1, 4)))[i, 0] for i in range(n)])
    k_pos, k_neg = actuation.agonist_channels(spec)
    out = np.repeat(pre[:, None], 4, axis=1).copy()
    for i in range(n):
        if tau[i] == 0.0:
            continue
        th = st.channel_angle_for_moment(abs(tau[i]) + m_pre[i], i)
        v = actuation.fill_from_bend_angle(th / ascale[i], scale[i])
        out[i, k_pos if tau[i] > 0 else k_neg] = v
    return out
