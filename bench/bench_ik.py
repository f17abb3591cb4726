"""Benchmark: inverse kinematics (Algorithm 5's inverseKin), speed against error.

The dedicated active-set SQP of :mod:`softarm.ik` against scipy SLSQP and casadi IPOPT on the
same problem (same objective, constraints and analytic derivatives), over random reachable
targets of the default arm; and the positioning loop's case, a warm start from a nearby
configuration. Times are reported with ratios against the baselines of this run.

Second part (``--positioning N``, default 20): Algorithm 5 end to end in the simulator —
sim_hardware (stage at 4 rad/s), state_estimator, configuration_controller and positioner as
processes — over N random reachable targets, the distance error distribution and the time to
reach. ``--scene kinematic`` (default; written to ``positioning.json``): targets with a
straight base, the positioner's target correction on (default) against off (the printed loop)
as the baseline of the same run. ``--scene hanging`` (dynamic: gas, PCC dynamics under
gravity; ``positioning_hanging.json``): statically reachable targets (the passive base in
gravity equilibrium, :func:`softarm_control.experiments.positioning.random_targets`), the
simulator in lockstep with the controller, mid-move re-planning with the base at rest (default)
against off (``--variants 2``) and against re-planning on any base change (``--variants 3``).
``--name SUFFIX`` writes ``positioning[_scene]_SUFFIX.json`` instead (runs to keep side by side).

Run: ``scripts/run.sh python bench/bench_ik.py [--targets 1000] [--positioning 20] [--scene S]``.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import fast_stage_scene, table, write_result  # noqa: E402

from softarm.arc import casadi_backend, planar_arc  # noqa: E402
from softarm.arm import ArmSpec  # noqa: E402
from softarm.ik import (default_theta_bounds, inverse_kin, planar_bounds_from_spec,  # noqa: E402
                        planar_tip_derivatives)
from softarm.kinematics import THETA0_HANGING, planar_endpoints_batch, planar_to_base  # noqa: E402


def random_reachable(n: int, L, lo, hi, rng, base_abs: float = 2.0) -> np.ndarray:
    """(n, N) random feasible configurations: base in ±base_abs, angles within θ₀ ± π/2."""
    out = []
    tb = default_theta_bounds()
    while len(out) < n:
        k = np.concatenate([[rng.uniform(-base_abs, base_abs)], rng.uniform(lo[1:], hi[1:])])
        ang = THETA0_HANGING + np.cumsum(k * L)
        if np.all((ang[1:] >= tb[0]) & (ang[1:] <= tb[1])):
            out.append(k)
    return np.array(out)


def constraints_matrix(k1, L, lo, hi):
    """Linear angle constraints A z ∈ [a_lo, a_hi] on the free curvatures (every segment end)."""
    n = L.shape[0] - 1
    A = np.tril(np.ones((n, n))) * L[1:]
    base = THETA0_HANGING + k1 * L[0]
    tb = default_theta_bounds()
    return A, tb[0] - base, tb[1] - base


def solve_slsqp(x, y, k1, L, lo, hi, z0):
    from scipy.optimize import minimize

    w = L[1:]
    A, alo, ahi = constraints_matrix(k1, L, lo, hi)
    tgt = np.array([x, y])

    def tipfun(z):
        return planar_tip_derivatives(np.concatenate(([k1], z)), L, hessian=False)

    cons = [{'type': 'eq', 'fun': lambda z: tipfun(z)[0] - tgt, 'jac': lambda z: tipfun(z)[2][:, 1:]},
            {'type': 'ineq', 'fun': lambda z: np.concatenate([A @ z - alo, ahi - A @ z]),
             'jac': lambda z: np.vstack([A, -A])}]
    r = minimize(lambda z: 0.5 * float(np.sum(w * z * z)), z0, jac=lambda z: w * z, method='SLSQP',
                 bounds=list(zip(lo[1:], hi[1:])), constraints=cons,
                 options={'ftol': 1e-12, 'maxiter': 200})
    z = r.x
    res = float(np.linalg.norm(tipfun(z)[0] - tgt))
    return np.concatenate(([k1], z)), res


class Ipopt:
    """The same problem as a compiled casadi NLP, solved by IPOPT (exact Hessian)."""

    def __init__(self, L, lo, hi):
        import casadi as ca

        n = L.shape[0] - 1
        z = ca.SX.sym('z', n)
        p = ca.SX.sym('p', 3)          # x, y, k1
        k = ca.vertcat(p[2], z)
        xp = casadi_backend()
        ang = THETA0_HANGING
        x_tip = y_tip = 0.0
        for j in range(L.shape[0]):
            phi = k[j] * L[j]
            dx, dy = planar_arc(ang, phi, float(L[j]), xp)      # the model's arc, on casadi
            x_tip, y_tip = x_tip + dx, y_tip + dy
            ang = ang + phi
        A, _, _ = constraints_matrix(0.0, L, lo, hi)
        g = ca.vertcat(x_tip - p[0], y_tip - p[1], ca.mtimes(ca.DM(A), z))
        f = 0.5 * ca.sum1(ca.DM(L[1:]) * z * z)
        self.solver = ca.nlpsol('ik', 'ipopt', {'x': z, 'p': p, 'f': f, 'g': g},
                                {'ipopt.print_level': 0, 'print_time': False, 'ipopt.tol': 1e-12,
                                 'ipopt.constr_viol_tol': 1e-10, 'ipopt.sb': 'yes'})
        self.L, self.lo, self.hi = L, lo, hi

    def __call__(self, x, y, k1, z0):
        L = self.L
        _, alo, ahi = constraints_matrix(k1, L, self.lo, self.hi)
        r = self.solver(x0=z0, p=[x, y, k1], lbx=self.lo[1:], ubx=self.hi[1:],
                        lbg=np.concatenate([[0, 0], np.full(L.shape[0] - 1, alo)]),
                        ubg=np.concatenate([[0, 0], np.full(L.shape[0] - 1, ahi)]))
        kap = np.concatenate(([k1], np.asarray(r['x']).reshape(-1)))
        res = float(np.linalg.norm(planar_endpoints_batch(kap, L)[-1] - [x, y]))
        return kap, res


def run(n_targets: int, seed: int) -> dict:
    spec = ArmSpec.default()
    L = np.asarray(spec.total_lengths, dtype=float)
    lo, hi = planar_bounds_from_spec(spec)
    rng = np.random.default_rng(seed)
    K = random_reachable(n_targets, L, lo, hi, rng)
    T = planar_endpoints_batch(K, L)[:, -1, :]
    # warm start for the loop's case: a configuration 1 1/m (rms) away from the target's
    warm = K + rng.normal(0, 1.0, K.shape)
    warm[:, 0] = K[:, 0]
    ipopt = Ipopt(L, lo, hi)
    rows = []
    tol = 1e-9
    neutral = np.ones(L.shape[0] - 1)   # a slight uniform bend: the straight arm is singular
    solvers = {
        'inverse_kin auto (neutral)': lambda i: _ours(T[i], K[i, 0], L, lo, hi, None, tol, 'auto'),
        'inverse_kin auto (warm)': lambda i: _ours(T[i], K[i, 0], L, lo, hi, warm[i], tol, 'auto'),
        'own active-set SQP only (neutral)': lambda i: _ours(T[i], K[i, 0], L, lo, hi, None, tol, 'sqp'),
        'casadi sqpmethod only (neutral)': lambda i: _ours(T[i], K[i, 0], L, lo, hi, None, tol, 'casadi'),
        'scipy SLSQP (neutral)': lambda i: solve_slsqp(T[i, 0], T[i, 1], K[i, 0], L, lo, hi, neutral),
        'casadi IPOPT (neutral)': lambda i: ipopt(T[i, 0], T[i, 1], K[i, 0], neutral),
    }
    # Round-robin over the solvers for every target, so that the load of a shared machine
    # falls on all of them alike.
    raw = {name: {'times': np.empty(n_targets), 'res': np.empty(n_targets),
                  'obj': np.empty(n_targets)} for name in solvers}
    names = list(solvers)
    for i in range(n_targets):
        for j in range(len(names)):
            name = names[(i + j) % len(names)]
            t0 = time.perf_counter()
            kap, r = solvers[name](i)
            raw[name]['times'][i] = time.perf_counter() - t0
            raw[name]['res'][i] = r
            raw[name]['obj'][i] = 0.5 * float(np.sum(L[1:] * kap[1:] ** 2))
    base = raw['scipy SLSQP (neutral)']
    ipo = raw['casadi IPOPT (neutral)']
    for name, d in raw.items():
        med = float(np.median(d['times']))
        rows.append({
            'solver': name,
            'median_ms': med * 1e3,
            'p99_ms': float(np.percentile(d['times'], 99)) * 1e3,
            'speedup_vs_slsqp': float(np.median(base['times'])) / med,
            'speedup_vs_ipopt': float(np.median(ipo['times'])) / med,
            'solved_1e-6_m': float(np.mean(d['res'] <= 1e-6)),
            'max_residual_m': float(np.max(d['res'])),
            'median_residual_m': float(np.median(d['res'])),
            # local optimum no worse than IPOPT's (same problem, both exact)
            'obj_le_ipopt': float(np.mean(d['obj'] <= ipo['obj'] + 1e-7 * (1 + np.abs(ipo['obj'])))),
        })
    return {'targets': n_targets, 'seed': seed, 'rows': rows,
            'arm': spec.name, 'lengths_m': L.tolist(), 'kappa_bounds': [lo.tolist(), hi.tolist()]}


def _ours(t, k1, L, lo, hi, init, tol, method):
    r = inverse_kin(float(t[0]), float(t[1]), float(k1), L, kappa_bounds=(lo, hi), kappa_init=init,
                    tol=tol, method=method)
    return r.kappa, r.residual


def run_positioning(n: int, seed: int, scene_name: str = 'kinematic', variants: int = 2,
                    real_time_factor: float = -1.0) -> dict:
    """Algorithm 5 on the simulated graph: distance and time over ``n`` targets, per variant."""
    import tempfile

    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from softarm_control.bringup import launch_graph, ros_network
    from softarm_control.commander import SoftArmCommander, TaskResult

    spec = ArmSpec.default()
    L = np.asarray(spec.total_lengths, dtype=float)
    lo, hi = planar_bounds_from_spec(spec)
    rng = np.random.default_rng(seed)
    dynamic = scene_name != 'kinematic'
    if dynamic:
        from softarm_control.experiments.positioning import random_targets

        targets = [p for p, _, _ in random_targets(n, seed)]
        cases = (('mid-move re-plan at rest (default)', {}),
                 ('await each shape goal', {'replan_base_change': 0.0}),
                 # the re-plan before replan_quiet_window: on every base change, swinging or not
                 ('mid-move re-plan on any change', {'replan_quiet_window': 0.0}))
    else:
        K = random_reachable(n, L, 0.4 * lo, 0.4 * hi, rng, base_abs=0.0)
        gam = rng.uniform(-math.pi, math.pi, n)
        targets = [planar_to_base(planar_endpoints_batch(k, L)[-1], g) for k, g in zip(K, gam)]
        cases = (('target correction (default)', {}),
                 ('printed loop (no correction)', {'correct_target': False}))
    # before the contexts below: every variant's graph and this process share the domain
    net = ros_network('sim')
    rows, raw = [], {}
    with tempfile.TemporaryDirectory(prefix='bench-positioning-') as tmp:
        scene_path, scene = fast_stage_scene(scene_name, Path(tmp))
        for variant, pos_params in cases[:variants]:
            ctx = Context()
            rclpy.init(context=ctx, domain_id=net.domain_id)
            arm = SoftArmCommander('bench_positioning', context=ctx, track_reference=False,
                                   parameter_overrides=[Parameter('use_sim_time', value=True)])
            dist, wall, sim, iters, ok, msgs = [], [], [], [], [], []
            try:
                with launch_graph('sim', scene=str(scene_path), log_dir=Path(tmp) / variant[:6],
                                  params={'positioner': pos_params,
                                          'sim_hardware': {'lockstep': dynamic,
                                                           'real_time_factor': real_time_factor}}):
                    # the loop closes once arm/state comes steadily (3 s of sim time)
                    if not arm.wait_until_ready(timeout=90.0, actions=('arm/move_to_point',), steady_for=3.0):
                        raise TimeoutError('the graph did not come up within 90 s')
                    for t in targets:
                        t0, s0 = time.monotonic(), arm.now()
                        if not arm.move_to_point(t, timeout=30.0):
                            raise TimeoutError(arm.task_message())
                        if arm.wait_for_task(timeout=300.0) is TaskResult.UNKNOWN:
                            raise TimeoutError('no answer within 300 s')
                        wall.append(time.monotonic() - t0)
                        sim.append(arm.now() - s0)
                        r = arm.result_detail()
                        dist.append(r.distance)
                        iters.append(r.iterations)
                        ok.append(bool(r.success))
                        msgs.append(r.message)
            finally:
                arm.destroy()
                ctx.try_shutdown()
            d = np.asarray(dist, dtype=float)
            raw[variant] = {'distance_m': d.tolist(), 'wall_s': wall, 'sim_s': sim, 'iterations': iters,
                            'success': ok, 'message': msgs}
            rows.append({'variant': variant, 'success_rate': float(np.mean(ok)),
                         'distance_median_mm': float(np.nanmedian(d)) * 1e3,
                         'distance_p90_mm': float(np.nanpercentile(d, 90)) * 1e3,
                         'distance_max_mm': float(np.nanmax(d)) * 1e3,
                         'within_5mm': float(np.mean(d <= 0.005)),
                         'time_median_s': float(np.median(wall)), 'time_p90_s': float(np.percentile(wall, 90)),
                         'sim_time_median_s': float(np.median(sim)),
                         'iterations_median': float(np.median(iters))})
    base = rows[-1]
    for r in rows:
        r['time_ratio_vs_baseline'] = r['time_median_s'] / base['time_median_s']
        r['median_error_ratio_vs_baseline'] = r['distance_median_mm'] / base['distance_median_mm']
    return {'targets': n, 'seed': seed, 'scene': f'{scene_name}, stage 4 rad/s'
            + (', sim_hardware lockstep' if dynamic else ''), 'real_time_factor': real_time_factor,
            'baseline': base['variant'],
            'tolerance_m': 0.002, 'rows': rows, 'raw': raw}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--targets', type=int, default=1000)
    ap.add_argument('--seed', type=int, default=9)
    ap.add_argument('--positioning', type=int, default=20,
                    help='targets of the simulated positioning part (0 = skip)')
    ap.add_argument('--scene', choices=('kinematic', 'hanging'), default='kinematic',
                    help='scene of the positioning part')
    ap.add_argument('--real-time-factor', type=float, default=-1.0,
                    help="sim_hardware's real_time_factor for the positioning part (< 0 = the scene's)")
    ap.add_argument('--variants', type=int, default=2, choices=(1, 2, 3),
                    help='1 = only the default positioner (no baseline run); 3 = hanging scene '
                         'only: also the mid-move re-plan on any base change')
    ap.add_argument('--name', default='',
                    help='suffix of the positioning result file (letters, digits, _ and -)')
    a = ap.parse_args(argv)
    if a.name and not all(c.isalnum() or c in '_-' for c in a.name):
        ap.error(f'--name must be letters, digits, _ and -, got {a.name!r}')
    if a.variants == 3 and a.scene == 'kinematic':
        ap.error('--variants 3 is for the hanging scene (the kinematic scene has 2 variants)')
    if a.targets > 0:
        out = run(a.targets, a.seed)
        path = write_result('ik', out)
        print(table(out['rows'], floatfmt='.3g'))
        print(f'-> {path}')
    if a.positioning > 0:
        pos = run_positioning(a.positioning, a.seed, a.scene, a.variants, a.real_time_factor)
        name = 'positioning' if a.scene == 'kinematic' else f'positioning_{a.scene}'
        path = write_result(name + (f'_{a.name}' if a.name else ''), pos)
        print(table(pos['rows'], floatfmt='.3g'))
        print(f'-> {path}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
