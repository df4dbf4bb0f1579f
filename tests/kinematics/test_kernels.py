"""The compiled kernels against the numpy functions they replace, on seeded random input."""
import importlib.util
import warnings
from pathlib import Path

import numpy as np
import pytest

from kinematics import (WENGER_CHABLAT, ArchitectureSingularityError, Geometry, det_a, fk_polynomial,
                        forward_kinematics, inverse_kinematics, normalized_det_a, sample_poses, solution_counts,
                        track_assembly_mode, within_limits, wrap_angle)
from kinematics import _kernels as kernels, _root_kernels as root_kernels
from kinematics.continuation import _track_numpy
from kinematics.jacobian import _det_numpy
from other_geometries import NEW_FAMILIES, OBTUSE_BASE, SECOND

GEOMETRIES = pytest.mark.parametrize("geometry", [WENGER_CHABLAT, SECOND, OBTUSE_BASE], ids=["seed", "second", "third"])

CORNERS = np.array([[(c >> a) & 1 for a in range(3)] for c in range(8)], dtype=float) * 2 - 1


def random_paths(geometry, rng, k, steps, spread):
    """Start poses and straight joint paths from their leg lengths to random nearby ones."""
    poses = sample_poses(geometry, k, rng)
    start = inverse_kinematics(geometry, poses)
    end = np.maximum(start + rng.normal(scale=spread, size=start.shape), 1.0)
    fraction = np.linspace(0.0, 1.0, steps)
    return poses, start[:, None] + fraction[None, :, None] * (end - start)[:, None]


@GEOMETRIES
@pytest.mark.parametrize("allow_sign_change", [False, True])
def test_track_kernel_matches_the_numpy_reference(geometry, allow_sign_change):
    rng = np.random.default_rng(11)
    # More tracks than one chunk: the kernel runs on threads.
    poses, paths = random_paths(geometry, rng, 600, 50, 3.0)
    compiled = track_assembly_mode(geometry, poses, paths, allow_sign_change=allow_sign_change)
    reference = _track_numpy(geometry, poses, paths, allow_sign_change=allow_sign_change)
    # Both outcomes occur, so the comparison sees lost and kept tracks.
    assert 0 < reference.ok.sum() < len(poses)
    np.testing.assert_array_equal(compiled.ok, reference.ok)
    np.testing.assert_array_equal(compiled.lost_at, reference.lost_at)
    np.testing.assert_array_equal(compiled.det_sign, reference.det_sign)
    np.testing.assert_array_equal(np.isnan(compiled.poses), np.isnan(reference.poses))
    np.testing.assert_allclose(compiled.poses, reference.poses, rtol=0, atol=1e-9)


@GEOMETRIES
def test_tracked_poses_meet_the_leg_lengths_and_stay_in_the_start_mode(geometry):
    """FK continuation against FK itself: every kept point is an FK solution, the nearest to its predecessor."""
    rng = np.random.default_rng(12)
    poses, paths = random_paths(geometry, rng, 60, 30, 1.0)
    tracking = track_assembly_mode(geometry, poses, paths)
    kept = ~np.isnan(tracking.poses[..., 0])
    np.testing.assert_allclose(inverse_kinematics(geometry, tracking.poses[kept]), paths[kept], atol=1e-6)
    track, step = np.nonzero(kept[:, 1:])
    step += 1
    fk = forward_kinematics(geometry, paths[track, step])
    delta = fk.poses - tracking.poses[track, step - 1][:, None]
    delta[..., 2] = (delta[..., 2] + np.pi) % (2 * np.pi) - np.pi
    nearest = np.nanargmin(np.where(fk.valid, np.linalg.norm(delta, axis=2), np.inf), axis=1)
    chosen = fk.poses[np.arange(len(track)), nearest]
    gap = chosen - tracking.poses[track, step]
    gap[:, 2] = (gap[:, 2] + np.pi) % (2 * np.pi) - np.pi
    # The tracker accepts a leg error up to 1e-7 max(rho); another branch is O(1) away.
    assert np.abs(gap).max() < 1e-4
    assert np.all(np.sign(normalized_det_a(geometry, tracking.poses[kept])) == np.repeat(
        tracking.det_sign[:, None], paths.shape[1], 1)[kept])


def test_track_handles_empty_and_single_step_input():
    empty = track_assembly_mode(WENGER_CHABLAT, np.zeros((0, 3)), np.zeros((0, 5, 3)))
    assert empty.poses.shape == (0, 5, 3) and empty.ok.shape == (0,)
    pose = sample_poses(WENGER_CHABLAT, 1, np.random.default_rng(3))
    single = track_assembly_mode(WENGER_CHABLAT, pose, inverse_kinematics(WENGER_CHABLAT, pose)[:, None])
    assert single.ok.tolist() == [True] and single.lost_at.tolist() == [1]
    with pytest.raises(ValueError, match="joint_paths"):
        track_assembly_mode(WENGER_CHABLAT, pose, np.zeros((2, 3, 3)))


def test_track_kernel_raises_no_warning_near_singular_poses():
    rng = np.random.default_rng(13)
    poses, paths = random_paths(WENGER_CHABLAT, rng, 200, 40, 8.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        tracking = track_assembly_mode(WENGER_CHABLAT, poses, paths, allow_sign_change=True)
    assert (~tracking.ok).any()


def random_cells(geometry, rng, m, size):
    lower, upper = geometry.position_box()
    centres = np.column_stack([rng.uniform(lower[0], upper[0], m), rng.uniform(lower[1], upper[1], m),
                               rng.uniform(-np.pi, np.pi, m)])
    return centres, rng.uniform(0.1, 1.0, (m, 3)) * np.array([size, size, size / 5])


def det_sign_reference(geometry, centres, half):
    points = np.concatenate([centres[:, None], centres[:, None] + CORNERS * half[:, None]], axis=1)
    signs = np.sign(normalized_det_a(geometry, points.reshape(-1, 3))).reshape(len(centres), 9)
    return np.where(np.all(signs == signs[:, :1], axis=1), signs[:, 0], 0)


@GEOMETRIES
def test_det_sign_kernels_match_normalized_det_a(geometry):
    rng = np.random.default_rng(14)
    # More cells than one chunk (kernels.in_row_chunks): the kernels run on threads.
    centres, half = random_cells(geometry, rng, 20000, 2.0)
    base, platform = kernels.geometry_arrays(geometry)
    np.testing.assert_array_equal(kernels.det_signs(base, platform, centres),
                                  np.sign(normalized_det_a(geometry, centres)))
    expected = det_sign_reference(geometry, centres, half)
    assert {-1, 0, 1} <= set(expected.tolist())
    np.testing.assert_array_equal(kernels.cell_det_signs(base, platform, centres, half, CORNERS), expected)


@GEOMETRIES
def test_straddling_children_is_the_cell_test_on_each_child(geometry):
    from octree_store.workspace import _CHILD_CORNERS, _LATTICE

    rng = np.random.default_rng(15)
    centres, half = random_cells(geometry, rng, 20000, 3.0)
    base, platform = kernels.geometry_arrays(geometry)
    straddle = kernels.straddling_children(base, platform, centres, half, _LATTICE, _CHILD_CORNERS, CORNERS)
    children = (centres[:, None] + CORNERS * half[:, None] / 2).reshape(-1, 3)
    expected = det_sign_reference(geometry, children, np.repeat(half / 2, 8, axis=0)) == 0
    assert 0 < expected.sum() < len(expected)
    np.testing.assert_array_equal(straddle.ravel(), expected)


@GEOMETRIES
def test_workspace_status_matches_ik_and_the_leg_bound(geometry):
    from octree_store.joint_space import leg_variation

    rng = np.random.default_rng(16)
    centres, half = random_cells(geometry, rng, 20000, 1.5)
    joints = inverse_kinematics(geometry, centres)
    delta = leg_variation(geometry, half)
    inside = np.all((joints - delta >= geometry.rho_min) & (joints + delta <= geometry.rho_max), axis=1)
    outside = np.any((joints + delta < geometry.rho_min) | (joints - delta > geometry.rho_max), axis=1)
    expected = np.where(inside, 1, np.where(outside, 0, 2))
    assert set(expected.tolist()) == {0, 1, 2}
    status = kernels.workspace_status(*kernels.geometry_arrays(geometry), geometry.platform_radii,
                                      geometry.rho_min, geometry.rho_max, centres, half)
    np.testing.assert_array_equal(status, expected)
    # Cells of size 0 are points: inside exactly where within_limits says (verify.grid_aspects).
    points = kernels.workspace_status(*kernels.geometry_arrays(geometry), geometry.platform_radii,
                                      geometry.rho_min, geometry.rho_max, centres, np.zeros_like(half))
    assert set(points.tolist()) == {0, 1}
    np.testing.assert_array_equal(points == 1, within_limits(geometry, joints))


@GEOMETRIES
def test_inverse_kinematics_is_the_platform_points_formula_to_the_last_bit(geometry):
    from kinematics import platform_points

    rng = np.random.default_rng(17)
    # More poses than one chunk (the kernel runs on threads), orientations over several turns.
    poses = np.column_stack([rng.uniform(-40, 40, (40000, 2)), rng.uniform(-20, 20, 40000)])
    legs = platform_points(geometry, poses) - geometry.base
    np.testing.assert_array_equal(inverse_kinematics(geometry, poses), np.hypot(legs[..., 0], legs[..., 1]))
    # A strided, read-only view gives the same numbers.
    view = np.repeat(poses, 2, axis=0)[::2]
    view.flags.writeable = False
    np.testing.assert_array_equal(inverse_kinematics(geometry, view), inverse_kinematics(geometry, poses))


def near_singular_joints(geometry, rng, share=2e-3, samples=600000):
    """Joint vectors of poses close to the singular surface: where roots of E nearly coincide."""
    poses = sample_poses(geometry, samples, rng)
    return inverse_kinematics(geometry, poses[np.abs(normalized_det_a(geometry, poses)) < share])


@GEOMETRIES
@pytest.mark.slow
def test_solution_counts_are_the_forward_kinematics_counts(geometry):
    rng = np.random.default_rng(17)
    uniform = geometry.rho_min + rng.random((40000, 3)) * (geometry.rho_max - geometry.rho_min)
    near = near_singular_joints(geometry, rng)
    assert len(near) > 300
    for joints in (uniform, near):
        expected = forward_kinematics(geometry, joints).count
        np.testing.assert_array_equal(solution_counts(geometry, joints), expected)
    assert len(set(forward_kinematics(geometry, uniform).count.tolist())) >= 3


@pytest.mark.slow
def test_solution_counts_hand_uncertain_vectors_to_the_full_solver():
    """Near double roots the kernel does not certify a count: those rows are a real share near singularities."""
    import kinematics.forward as forward

    rng = np.random.default_rng(18)
    joints = near_singular_joints(WENGER_CHABLAT, rng)
    model = WENGER_CHABLAT.solver_model
    real, scale = forward._coefficients(model, joints, 1e-9 * joints.max())
    count, undecided = root_kernels.root_counts(real, forward._ROUNDING * forward._BERNSTEIN_GAIN * scale,
                                           forward._TO_BERNSTEIN, forward._CHARTS, 6)
    assert 0 < undecided.mean() < 0.5
    certified = ~undecided
    np.testing.assert_array_equal(count[certified], forward_kinematics(WENGER_CHABLAT, joints[certified]).count)


def test_solution_counts_raise_as_forward_kinematics_does():
    congruent = Geometry.from_dict({"base": [[0, 0], [10, 0], [0, 8]], "platform": [[0, 0], [10, 0], [0, 8]],
                                    "rho_min": 1, "rho_max": 20})
    with pytest.raises(ArchitectureSingularityError):
        solution_counts(congruent, [[5.0, 5.0, 5.0]])
    with pytest.raises(ValueError, match="joints"):
        solution_counts(WENGER_CHABLAT, [[1.0, -2.0, 3.0]])
    assert solution_counts(WENGER_CHABLAT, np.zeros((0, 3))).shape == (0,)


def _bench_fk():
    """benchmarks/bench_fk.py, whose numpy.roots baseline is the oracle here."""
    path = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_fk.py"
    spec = importlib.util.spec_from_file_location("bench_fk", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench


def _eigenvalue_path(geometry, joints, tol):
    """forward_kinematics's fallback on every joint vector: companion eigenvalues, then poses."""
    import kinematics.forward as forward

    model = geometry.solver_model
    real, scale = forward._coefficients(model, joints, tol)
    n = len(joints)
    result = forward.ForwardSolutions(poses=np.full((n, 6, 3), np.nan), count=np.zeros(n, dtype=int),
                                      det_a=np.full((n, 6), np.nan), residual=np.full((n, 6), np.nan))
    forward._fallback(model, joints, real, scale, tol, np.arange(n), result)
    return result


def _matched(geometry, found, reference):
    """Whether every pose of ``reference`` (k, 3) has one in ``found`` (m, 3) within 1e-9 of the platform's size."""
    if not len(reference):
        return True
    if not len(found):
        return False
    length = geometry.characteristic_length
    delta = reference[:, None, :] - found[None, :, :]
    delta[..., 2] = np.angle(np.exp(1j * delta[..., 2])) * length
    return bool(np.linalg.norm(delta, axis=-1).min(axis=1).max() < 1e-9 * max(length, 1.0))


@GEOMETRIES
def test_fast_path_kernel_matches_the_eigenvalue_path_and_the_numpy_roots_oracle(geometry):
    import kinematics.forward as forward

    rng = np.random.default_rng(23)
    uniform = geometry.rho_min + rng.random((3000, 3)) * (geometry.rho_max - geometry.rho_min)
    near = near_singular_joints(geometry, rng, samples=100000)
    assert len(near) > 50
    joints = np.concatenate([uniform, near])
    tol = 1e-9 * joints.max()
    model = geometry.solver_model
    real, scale = forward._coefficients(model, joints, tol)
    *arrays, fallback = root_kernels.fast_solutions(real, forward._ROUNDING * forward._BERNSTEIN_GAIN * scale, joints,
                                                    tol, forward._KERNEL_TABLES, model.kernel_arrays,
                                                    model.length_scale, 6)
    fast = forward.ForwardSolutions(*arrays)
    # The kernel answers nearly every uniform vector itself.
    assert fallback[: len(uniform)].mean() < 0.01
    answered = np.nonzero(~fallback)[0]
    # Each solution meets its leg lengths (IK is independent of FK), sorted by phi, det A at the pose.
    valid = fast.valid[answered]
    poses = fast.poses[answered][valid]
    legs = inverse_kinematics(geometry, poses)
    assert np.abs(legs - np.repeat(joints[answered], fast.count[answered], axis=0)).max() < tol
    assert (np.diff(fast.poses[answered, :, 2], axis=1)[valid[:, 1:]] > 0).all()
    np.testing.assert_allclose(fast.det_a[answered][valid], det_a(geometry, poses), rtol=1e-9, atol=1e-9)
    assert np.isnan(fast.poses[answered][~valid]).all()
    # The eigenvalue path: the same counts, the same poses wherever they are not near a double root.
    eigen = _eigenvalue_path(geometry, joints[answered], tol)
    np.testing.assert_array_equal(fast.count[answered], eigen.count)
    conditioning = np.full(valid.shape, np.inf)
    conditioning[valid] = np.abs(normalized_det_a(geometry, poses))
    assert conditioning.min() < 1e-4  # the answered vectors do reach near-singular poses
    regular = conditioning.min(axis=1) > 1e-4
    for index in np.nonzero(regular)[0]:
        assert _matched(geometry, fast.solutions(answered[index]), eigen.solutions(index)), joints[answered[index]]
    # numpy.roots one vector at a time (the benchmark's baseline) on a subsample.
    bench = _bench_fk()
    sample = np.concatenate([answered[answered < len(uniform)][:150], answered[answered >= len(uniform)][:50]])
    coefficients, _ = fk_polynomial(geometry, joints[sample])
    for index, rho, row in zip(sample, joints[sample], coefficients):
        reference = bench.naive_forward(geometry, rho, row)
        mine = fast.solutions(index)
        if np.abs(normalized_det_a(geometry, mine)).min(initial=1.0) > 1e-4:
            assert len(mine) == len(reference), rho
            assert _matched(geometry, mine, reference), rho


def test_row_chunks_on_threads_give_the_one_call_answer():
    def compute(start, stop):
        rows = np.arange(start, stop)
        return rows * 2, np.stack([rows, -rows], axis=1)

    for n in (0, 5, 127, 128, 1000, 1001):
        chunked = kernels.in_row_chunks(compute, n, rows=64)
        for part, whole in zip(chunked, compute(0, n)):
            assert part.dtype == whole.dtype and part.shape == whole.shape
            np.testing.assert_array_equal(part, whole)
    np.testing.assert_array_equal(kernels.in_row_chunks(lambda start, stop: np.arange(start, stop), 300, rows=8),
                                  np.arange(300))


def _chunked_sum():
    total = kernels.in_row_chunks(lambda start, stop: np.arange(start, stop), 1000, rows=8).sum()
    raise SystemExit(0 if total == 999 * 1000 // 2 else 1)


def test_row_chunks_run_in_a_forked_child_after_the_parent_used_its_threads():
    """A forked child inherits the parent's pool object but not its threads: it must start its own, not hang."""
    import multiprocessing

    kernels.in_row_chunks(lambda start, stop: np.arange(start, stop), 1000, rows=8)
    child = multiprocessing.get_context("fork").Process(target=_chunked_sum)
    child.start()
    child.join(60)
    if child.is_alive():
        child.kill()
    assert child.exitcode == 0


@GEOMETRIES
def test_own_solutions_is_the_numpy_nearest_solution_to_the_last_bit(geometry):
    rng = np.random.default_rng(13)
    poses = sample_poses(geometry, 20000, rng)
    fk = forward_kinematics(geometry, inverse_kinematics(geometry, poses))
    solutions, valid = fk.poses.copy(), fk.valid.copy()
    # Rows the FK never gives: infinite and NaN gaps of valid slots, ties, NaN poses, no valid slot.
    solutions[:50, 0] = np.inf
    solutions[50:100, 0, 1] = -np.inf
    solutions[100:150, 0, 2] = np.nan
    solutions[150:200, 1] = solutions[150:200, 0]
    valid[:200, :2] = True
    poses[200:250] = np.nan
    valid[250:300] = False

    with np.errstate(invalid="ignore", over="ignore"):
        gap = [np.nan_to_num(solutions[..., axis] - poses[:, None, axis], nan=1e9) for axis in range(3)]
        gap[2] = wrap_angle(gap[2])
        distance = np.sqrt(gap[0] * gap[0] + gap[1] * gap[1] + gap[2] * gap[2])
    expected = np.argmin(np.where(valid, distance, np.inf), axis=1)
    np.testing.assert_array_equal(root_kernels.own_solutions(solutions, valid, poses), expected)
    # On the FK's own rows the pose finds itself: a distance of rounding size.
    mine = root_kernels.own_solutions(fk.poses, fk.valid, poses)[300:]
    rows = np.flatnonzero(fk.valid[300:].any(axis=1))
    assert np.abs(fk.poses[300:][rows, mine[rows], :2] - poses[300:][rows, :2]).max() < 1e-6


@pytest.mark.parametrize("name", ["seed", "second", "third", *sorted(NEW_FAMILIES)])
def test_det_kernel_is_the_numpy_formulation_bit_for_bit(name):
    """det A and its normalisation by the family's kernel: the floats of jacobian's numpy formulation, NaN and 0
    where the working mode has no inverse kinematics (the 3-PRR's and 3-RRR's poses out of reach)."""
    geometry = {"seed": WENGER_CHABLAT, "second": SECOND, "third": OBTUSE_BASE, **NEW_FAMILIES}[name]
    rng = np.random.default_rng(3)
    lower, upper = geometry.workspace_box()
    # In the workspace and anywhere in its box; more rows than one chunk, so on threads too.
    poses = np.vstack([sample_poses(geometry, 10_000, rng), rng.uniform(lower, upper, (10_000, 3))])
    det, normalized = _det_numpy(geometry, poses)
    np.testing.assert_array_equal(det_a(geometry, poses), det)
    np.testing.assert_array_equal(normalized_det_a(geometry, poses), normalized)
    assert np.isfinite(det[:10_000]).all()
    if name in NEW_FAMILIES:
        assert np.isnan(det).any() and not normalized[np.isnan(det)].any()


@pytest.mark.parametrize("name", sorted(NEW_FAMILIES))
def test_straddling_children_of_the_elbow_families_is_the_cell_test_on_each_child(name):
    """The 35 shared points of a cell (five phi, their cosines shared) against each child's own nine."""
    from octree_store.workspace import _CHILD_CORNERS, _LATTICE

    geometry = NEW_FAMILIES[name]
    rng = np.random.default_rng(17)
    lower, upper = geometry.workspace_box()
    centres = rng.uniform(lower, upper, (20000, 3))
    # Cells centred on phi = 0 and -0.0 too: sin(-0.0) is -0.0, and a shared sine must be the same float.
    centres[:200, 2], centres[200:400, 2] = 0.0, -0.0
    half = rng.uniform(0.05, 1.0, (20000, 3)) * np.array([1.0, 1.0, 0.2])
    straddle = geometry.straddling_children(centres, half, _LATTICE, _CHILD_CORNERS, CORNERS).ravel()
    children = (centres[:, None] + CORNERS * half[:, None] / 2).reshape(-1, 3)
    child_half = np.repeat(half / 2, 8, axis=0)
    # Each child's centre and corners, one det A sign each (0 out of reach).
    nine = geometry.det_signs(np.concatenate([children[:, None], children[:, None] + CORNERS * child_half[:, None]],
                                             axis=1).reshape(-1, 3)).reshape(-1, 9)
    mixed = (nine != nine[:, :1]).any(axis=1)
    signs = geometry.cell_det_signs(children, child_half, CORNERS)
    assert 0 < mixed.sum() < (~mixed).sum()
    # A child is kept where its nine signs differ, or where it may hold a serial singularity (its cell sign 0).
    assert straddle[mixed].all()
    np.testing.assert_array_equal(signs[~straddle], nine[~straddle, 0])
    assert not signs[straddle & ~mixed].any()


_BLAS_PROBE = """
import sys
import numpy as np
from kinematics import Manipulator, forward_kinematics
geometry = Manipulator.from_dict({spec!r})
joints = np.random.default_rng(19).uniform(*geometry.joint_box(), (300, 3))
fk = forward_kinematics(geometry, joints)
np.save(sys.argv[1], fk.poses)
print("scipy.linalg" in sys.modules, "scipy.linalg.cython_lapack" in sys.modules)
"""


def test_lapack_through_the_wrappers_alone_gives_the_same_bits(tmp_path):
    """A process that never imports scipy.linalg (kinematics/_kernels.py loads its two Cython wrappers alone)
    gets the very poses of this one, where scipy.linalg is imported: a moving-base family's FK calls LAPACK."""
    import subprocess
    import sys

    import scipy.linalg  # noqa: F401  (this process: numba found it the usual way)
    from other_geometries import PRR_EXAMPLE_SPEC

    geometry = NEW_FAMILIES["prr_example"]
    joints = np.random.default_rng(19).uniform(*geometry.joint_box(), (300, 3))
    expected = forward_kinematics(geometry, joints).poses
    out = tmp_path / "poses.npy"
    done = subprocess.run([sys.executable, "-c", _BLAS_PROBE.format(spec=PRR_EXAMPLE_SPEC), str(out)],
                          capture_output=True, text=True, timeout=300, cwd=Path(__file__).resolve().parents[2])
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["False", "True"]
    np.testing.assert_array_equal(np.load(out), expected)
