"""Inverse kinematics in the sagittal plane (Algorithm 5's ``inverseKin``) and the statically
reachable envelope (Marchese & Rus 2016, Section 6.3).

Planar coordinates follow Algorithm 4 (ARCHITECTURE.md, "Frames, units, signs"): ``(x, y) =
(x_sag, -z_sag)`` in metres, tangent angle θ measured from planar +x, the hanging arm starts at
θ₀ = 3π/2 (:data:`softarm.kinematics.THETA0_HANGING`) and a positive curvature κ [1/m] increases
the tangent angle. Segment index 0 is the passive base segment (the paper's segment 1); arrays
are ordered base → tip.

The problem solved by :func:`inverse_kin` (Section 6.3.1, (a)-(d))::

    min_κ   ½ Σᵢ Rᵢ κᵢ²                        weighted squared bending strain
    s.t.    tip(κ, L) = (x, y)                  (a) end effector at the goal
            κ₀ = κ_meas,1                       (b) passive base fixed at its measured curvature
            θ_min ≤ θₙ(κ) ≤ θ_max                (c) approach angle (and, by default, every
                                                    segment's end tangent, see below)
            κ_minᵢ ≤ κᵢ ≤ κ_maxᵢ, i ≥ 1          (d) curvature limits of the active segments

All inequality constraints are *linear* in κ (θₙ = θ₀ + Σ_{i≤n} κᵢLᵢ), only the tip position is
nonlinear. The modules:

* :mod:`~softarm.ik.model` — the forward model with its exact derivatives
  (:func:`planar_tip_derivatives`, :func:`segment_com_heights`), on the arc of :mod:`softarm.arc`;
* :mod:`~softarm.ik.problem` — the reduced problem in the active curvatures, bounds, grid seeds;
* :mod:`~softarm.ik.casadi_backend` — casadi's compiled ``sqpmethod`` on the same problem;
* :mod:`~softarm.ik.sqp` — the IK's own active-set SQP (low-strain approach, second-order
  correction, nearest-point phase);
* :mod:`~softarm.ik.solver` — :func:`inverse_kin`: casadi from the warm start, its answer
  verified, then the own SQP with coarse-grid restarts (the choice measured by
  ``bench/bench_ik.py``);
* :mod:`~softarm.ik.envelope` — :func:`reachable_envelope` and :func:`is_reachable`.

Its figure is :func:`softarm.figures.plot_envelope` (``python -m softarm.ik OUT.png``); the
positioner's policy around the solver (the sagittal target, the approach monitor) is
:mod:`softarm.positioning`. Nothing here imports a plotting library.
"""
from softarm.ik.envelope import ReachableEnvelope, is_reachable, reachable_envelope
from softarm.ik.model import planar_tip_derivatives, segment_com_heights
from softarm.ik.problem import default_theta_bounds, planar_bounds_from_spec
from softarm.ik.solver import IKResult, inverse_kin

__all__ = ['IKResult', 'ReachableEnvelope', 'default_theta_bounds', 'planar_tip_derivatives',
           'inverse_kin', 'is_reachable', 'reachable_envelope', 'segment_com_heights',
           'planar_bounds_from_spec']
