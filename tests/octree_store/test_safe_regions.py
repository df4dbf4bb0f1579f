"""Safe regions: against a brute-force oracle, and their property under FK continuation."""
import itertools

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from kinematics import WENGER_CHABLAT, forward_kinematics, inverse_kinematics, sample_poses, track_assembly_mode
from octree_store.analysis import Analysis
from octree_store.safe_regions import compatible_pairs, safe_regions, stays_in_joint_image
from octree_store.sampling import sample_leaves
from boundary_walks import boundary_segments, image_faces
from other_geometries import OBTUSE_BASE, SECOND, THIRD, WIDE_BASE


# -- the graph algorithm, against brute force --------------------------------
def _connected(nodes, glue):
    index = {n: i for i, n in enumerate(sorted(nodes))}
    edges = [(index[a], index[b]) for a, b in glue if a in index and b in index]
    rows, cols = zip(*edges) if edges else ((), ())
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(nodes),) * 2)
    return connected_components(graph, directed=False)[0] == 1


def _closed(nodes, component, glue):
    """The definition, literally: a chosen region glued into a chosen component continues into its choice."""
    chosen = {component[n] for n in nodes}
    return all(not (i in nodes and component[j] in chosen and j not in nodes)
               for a, b in glue for i, j in ((a, b), (b, a)))


def _oracle(aspect, component, glue, eligible):
    """Every subset of an aspect's eligible regions; keep the closed connected transversal pieces, then the maximal."""
    found = []
    for a in np.unique(aspect[eligible]):
        mine = [r for r in range(len(aspect)) if aspect[r] == a and eligible[r]]
        for size in range(1, len(mine) + 1):
            for choice in itertools.combinations(mine, size):
                if (len({component[r] for r in choice}) == size and _closed(set(choice), component, glue)
                        and _connected(choice, glue)):
                    found.append(frozenset(choice))
    return {s for s in found if not any(s < other for other in found)}


def _random_graph(rng):
    n = int(rng.integers(3, 12))
    aspect = rng.integers(0, 2, n)
    component = rng.integers(0, 4, n)
    eligible = rng.random(n) < 0.85
    # Glue joins regions of one aspect over different components, as glue_sheets does.
    glue = np.array([(i, j) for i in range(n) for j in range(i + 1, n)
                     if aspect[i] == aspect[j] and component[i] != component[j] and rng.random() < 0.45],
                    np.int64).reshape(-1, 2)
    return aspect, component, glue, eligible


@pytest.mark.parametrize("seed", range(40))
def test_safe_regions_match_brute_force(seed):
    rng = np.random.default_rng(seed)
    aspect, component, glue, eligible = _random_graph(rng)
    region_volume = rng.random(len(aspect)) * 10
    component_volume = rng.random(4) * 100
    safe = safe_regions(aspect, component, glue, region_volume, component_volume, eligible=eligible)
    got = [frozenset(np.nonzero(row)[0].tolist()) for row in safe.membership]
    assert set(got) == _oracle(aspect, component, [tuple(e) for e in glue.tolist()], eligible)
    assert len(got) == len(set(got))
    for k, members in enumerate(got):
        assert set(aspect[list(members)]) == {safe.aspect[k]}
        assert safe.workspace_volume[k] == pytest.approx(region_volume[list(members)].sum())
        assert safe.joint_volume[k] == pytest.approx(component_volume[sorted({component[m] for m in members})].sum())
    # Ordered by aspect, then by decreasing workspace volume.
    assert list(zip(safe.aspect, -safe.workspace_volume)) == sorted(zip(safe.aspect, -safe.workspace_volume))
    # A single eligible region is closed and connected: every one lies in some safe region.
    assert set(np.nonzero(safe.membership.any(axis=0))[0]) == set(np.nonzero(eligible)[0])


def test_compatibility_is_pairwise_closure():
    rng = np.random.default_rng(7)
    aspect, component, glue, eligible = _random_graph(rng)
    compatible = compatible_pairs(aspect, component, glue, eligible)
    edges = [tuple(e) for e in glue.tolist()]
    for i, j in itertools.product(range(len(aspect)), repeat=2):
        expected = (i != j and eligible[i] and eligible[j] and aspect[i] == aspect[j]
                    and component[i] != component[j] and _closed({i, j}, component, edges))
        assert compatible[i, j] == expected


def test_a_sheet_glued_to_two_sheets_across_folds_stays_alone():
    # The seed's pattern around a cusp: sheets 0, 1, 2 over a 6-solution
    # component, 3 and 4 over a 4-solution one.  Sheet 3 is the continuation
    # of 0 across one fold patch and of 1 across another (where 0 dies), so
    # neither 0 nor 1 can go with 3, and 3 with no sheet over the first
    # component; 2 always continues into 4.
    aspect = np.zeros(5, np.int64)
    component = np.array([0, 0, 0, 1, 1])
    glue = np.array([[0, 3], [1, 3], [2, 4]])
    safe = safe_regions(aspect, component, glue, np.ones(5), np.ones(2))
    assert sorted(np.nonzero(row)[0].tolist() for row in safe.membership) == [[0], [1], [2, 4], [3]]


@pytest.mark.parametrize("kwargs, message", [
    ({"region_component": np.zeros(2, np.int64)}, "same shape"),
    ({"glue": np.array([[0, 5]])}, "glue must hold region indices"),
    ({"eligible": np.ones(2, bool)}, "eligible must have shape"),
    ({"region_volume": np.ones(2)}, "region_volume must have shape"),
    ({"component_volume": np.ones(1)}, "one entry per basic component"),
])
def test_bad_input_is_a_value_error(kwargs, message):
    arguments = {"region_aspect": np.zeros(3, np.int64), "region_component": np.array([0, 1, 1]),
                 "glue": np.array([[0, 1]]), "region_volume": np.ones(3), "component_volume": np.ones(2)}
    with pytest.raises(ValueError, match=message):
        safe_regions(**{**arguments, **kwargs})


# -- on built analyses --------------------------------------------------------
@pytest.fixture(scope="module")
def second_analysis(shared_analysis):
    """The second geometry at depth 7 (about 40 s on an idle core, built once per run)."""
    return shared_analysis(SECOND, 7)


@pytest.fixture(params=["seed", "second"])
def analysis(request, seed_analysis_depth7):
    return seed_analysis_depth7 if request.param == "seed" else request.getfixturevalue("second_analysis")


@pytest.mark.slow
def test_summary_volumes_against_the_leaves(analysis):
    entries = analysis.summary.safe_regions
    tree, labels, space = analysis.tree, analysis.labels, analysis.joint_space
    joint_volume = space.tree.volumes()
    for k, entry in enumerate(entries):
        assert entry.id == k
        members = list(entry.basic_regions)
        assert set(analysis.regions.aspect[members]) == {entry.aspect}
        in_region = np.isin(labels.basic_region, members)
        assert entry.workspace_volume == pytest.approx(tree.volumes()[in_region].sum(), rel=1e-9)
        components = analysis.regions.basic_component[members]
        assert len(set(components)) == len(members)
        # A component's volume is its unmarked leaves' and its sampled share of the marked set (version 7).
        assert entry.joint_volume == pytest.approx(space.component_volumes()[components].sum(), rel=1e-9)
        assert entry.joint_volume >= joint_volume[np.isin(space.component, components)].sum() * (1 - 1e-9)
    # Beyond single regions: measured, three safe regions of two or more regions
    # per aspect on the seed, one per aspect on the second geometry.
    multi = [e for e in entries if len(e.basic_regions) >= 2]
    assert {e.aspect for e in multi} == set(range(len(analysis.summary.aspects)))


@pytest.mark.slow
def test_the_safe_regions_survive_a_round_trip(seed_analysis_depth7):
    loaded = Analysis.from_arrays(seed_analysis_depth7.geometry, seed_analysis_depth7.depth,
                                  seed_analysis_depth7.summary, seed_analysis_depth7.to_arrays())
    assert np.array_equal(loaded.safe_regions.membership, seed_analysis_depth7.safe_regions.membership)
    entries = seed_analysis_depth7.summary.safe_regions
    assert [tuple(np.nonzero(row)[0].tolist()) for row in loaded.safe_regions.membership] == [
        e.basic_regions for e in entries]


@pytest.mark.slow
def test_classify_marks_the_safe_regions_of_each_pose(seed_analysis_depth7):
    poses = sample_poses(seed_analysis_depth7.geometry, 2000, np.random.default_rng(3))
    infos = seed_analysis_depth7.classify(poses)
    members = [set(e.basic_regions) for e in seed_analysis_depth7.summary.safe_regions]
    for info in infos:
        expected = tuple(k for k, m in enumerate(members) if info.basic_region in m)
        assert info.safe_regions == expected
    # Every resolved sheet is in a safe region; only poses left without a region, or in a fragment, are in none.
    assert sum(bool(info.safe_regions) for info in infos) > 0.97 * len(infos)


# -- the property: joint motions inside a safe region's joint image ----------
_CHECK_POINTS = 300  # joint points at which a motion's joint image is checked first
_TRACK_POINTS = 2400  # joint points tracked (and checked again where a motion fails)


def _motions(analysis, rng, per_region):
    """Random joint motions between poses of one safe region: straight, and through 1-2 waypoints.

    Returns the start and goal poses, the joint waypoints (m, 4, 3; a
    straight motion repeats its ends) and the safe region of each.
    """
    safe = analysis.safe_regions
    starts, goals, waypoints, owner = [], [], [], []
    for k, members in enumerate(safe.membership):
        leaves = np.nonzero(np.isin(analysis.labels.basic_region, np.nonzero(members)[0]))[0]
        poses = sample_leaves(analysis.tree, leaves, 8 * per_region, rng)
        info = analysis.classify_arrays(poses)
        poses = poses[info["safe_regions"][:, k] & ~info["on_boundary"]]
        count = min(len(poses) // 4, per_region)
        poses = poses[:4 * count].reshape(4, count, 3)
        joints = inverse_kinematics(analysis.geometry, poses.reshape(-1, 3)).reshape(poses.shape)
        kind = rng.integers(0, 3, count)  # 0 straight, 1 or 2 waypoints
        middle = np.where((kind >= 1)[:, None], joints[1], joints[0])
        second = np.where((kind == 2)[:, None], joints[2], middle)
        waypoints.append(np.stack([joints[0], middle, second, joints[3]], axis=1))
        starts.append(poses[0])
        goals.append(poses[3])
        owner.append(np.full(count, k))
    return np.concatenate(starts), np.concatenate(goals), np.concatenate(waypoints), np.concatenate(owner)


def _first_of_each(owner, keep, count):
    """The first ``count`` items kept of each owner, as a mask."""
    index = np.nonzero(keep)[0]
    rank = np.arange(len(index)) - np.searchsorted(owner[index], owner[index])
    mask = np.zeros(len(owner), bool)
    mask[index[rank < count]] = True
    return mask


def _follow(waypoints, points):
    """Piecewise-linear joint paths through the waypoints, ``points`` joint points each, evenly by length."""
    pieces = np.diff(waypoints, axis=1)
    length = np.linalg.norm(pieces, axis=2)
    ends = np.cumsum(length, axis=1)  # (m, p): where each piece ends along the path
    along = np.linspace(0.0, 1.0, points)[None, :] * ends[:, -1:]
    piece = np.minimum((along[:, :, None] > ends[:, None, :]).sum(axis=2), pieces.shape[1] - 1)
    rows = np.arange(len(waypoints))[:, None]
    begin = ends[rows, piece] - length[rows, piece]
    local = np.divide(along - begin, length[rows, piece], out=np.zeros_like(along), where=length[rows, piece] > 0)
    return waypoints[rows, piece] + np.clip(local, 0.0, 1.0)[:, :, None] * pieces[rows, piece]


def _at_goal(geometry, final, goals):
    """Whether each final pose is the goal rather than another FK solution of the goal's joints.

    Near the singular surface Newton's method leaves a pose error far above
    its leg-length tolerance, so a fixed distance would not do: the final
    pose must be nearer the goal than half the distance from the goal to
    any other solution.
    """
    fk = forward_kinematics(geometry, inverse_kinematics(geometry, goals))
    scale = np.array([1.0, 1.0, geometry.characteristic_length])

    def distance(a, b):
        delta = a - b
        delta[..., 2] = (delta[..., 2] + np.pi) % (2 * np.pi) - np.pi
        return np.linalg.norm(delta * scale, axis=-1)

    to_solutions = np.where(fk.valid, distance(np.nan_to_num(fk.poses), goals[:, None]), np.inf)
    sibling = np.sort(to_solutions, axis=1)[:, 1]  # the nearest is the goal itself
    return distance(np.nan_to_num(final, nan=1e9), goals) < sibling / 2


_FOLD_CANDIDATES = 4000  # joint segments per safe region for the motions across a fold
_FOLD_VOXELS = (1.0, 10.0)  # their joint length, in voxels


def _fold_motions(analysis, rng, per_region):
    """Short straight joint motions across a fold between two components of a safe region.

    The segments pass through points drawn all along the boundary of the
    marked image between each two of the safe region's components
    (``boundary_walks.boundary_segments``), in random directions, and are
    kept when they start and end in two different components of the safe
    region.  Start and goal are the ends' one FK solution that the analysis
    puts in the safe region, off its boundary at the start (ends with none
    or several are left out).

    Returns the start and goal poses, the joint waypoints (m, 4, 3, a
    straight motion: its ends repeated) and the safe region of each.
    """
    geometry, safe, space = analysis.geometry, analysis.safe_regions, analysis.joint_space
    starts, goals, waypoints, owner = [], [], [], []
    faces = image_faces(analysis)
    for k, members in enumerate(safe.membership):
        components = np.unique(analysis.regions.basic_component[members])
        if len(components) < 2:
            continue
        # As many segments from each component towards each other: two components may share a small
        # stretch of boundary beside their large ones.
        walks = _FOLD_CANDIDATES // (len(components) * (len(components) - 1))
        begin, end = np.concatenate([
            boundary_segments(analysis, rng, walks, rng.uniform(*_FOLD_VOXELS, walks), [c], [d], faces)
            for c, d in itertools.permutations(components, 2)], axis=1)
        first, last = space.component_of(begin), space.component_of(end)
        across = np.isin(first, components) & np.isin(last, components) & (first != last)
        begin, end = begin[across], end[across]
        ends = []
        for joints in (begin, end):
            fk = forward_kinematics(geometry, joints)
            row, slot = np.nonzero(fk.valid)
            info = analysis.classify_arrays(fk.poses[row, slot], fk=fk.take(row))
            in_region = info["safe_regions"][:, k]
            pose = np.full((len(joints), 3), np.nan)
            pose[row[in_region]] = fk.poses[row[in_region], slot[in_region]]
            single = np.bincount(row[in_region], minlength=len(joints)) == 1
            ends.append((pose, single, np.bincount(row[in_region & info["on_boundary"]], minlength=len(joints)) == 0))
        (start_pose, start_single, start_off), (goal, goal_single, _) = ends
        chosen = np.flatnonzero(start_single & start_off & goal_single)[:per_region]
        waypoints.append(np.stack([begin[chosen], begin[chosen], begin[chosen], end[chosen]], axis=1))
        starts.append(start_pose[chosen])
        goals.append(goal[chosen])
        owner.append(np.full(len(chosen), k))
    return np.concatenate(starts), np.concatenate(goals), np.concatenate(waypoints), np.concatenate(owner)


def _motion_failures(analysis, starts, goals, waypoints, owner):
    """Which motions inside their safe region's joint image fail to keep the assembly mode and arrive.

    Motions that leave the joint image at the checked points are left out
    first; a motion that fails must have left it between them (a sliver of
    another component, seen at ten times the tracking resolution, or far
    finer where the track was lost), which is asserted.

    Returns
    -------
    failed : array of bool, shape (n,)
    kept : array of bool, shape (m,)
        The motions inside the joint image (the n checked).
    """
    geometry, space, safe = analysis.geometry, analysis.joint_space, analysis.safe_regions
    chosen = np.zeros((len(safe.membership), space.n_components), bool)
    rows, columns = np.nonzero(safe.membership)
    chosen[rows, analysis.regions.basic_component[columns]] = True
    kept = stays_in_joint_image(geometry, space, _follow(waypoints, _CHECK_POINTS), chosen[owner])
    starts, goals, waypoints, owner = starts[kept], goals[kept], waypoints[kept], owner[kept]
    tracking = track_assembly_mode(geometry, starts, _follow(waypoints, _TRACK_POINTS))
    # Lost near the singular surface: track again, ten times finer.
    lost = np.nonzero(~tracking.ok)[0]
    final = tracking.final.copy()
    completed = tracking.ok.copy()
    lost_at = np.full(len(owner), -1)
    if len(lost):
        again = track_assembly_mode(geometry, starts[lost], _follow(waypoints[lost], 10 * _TRACK_POINTS))
        final[lost], completed[lost] = again.final, again.ok
        lost_at[lost] = np.where(again.ok, -1, again.lost_at)
    in_region = analysis.classify_arrays(np.nan_to_num(final))["safe_regions"][np.arange(len(owner)), owner]
    # Every motion ends at the goal's joints, so keeping the assembly mode is arriving.
    failed = ~(completed & in_region & _at_goal(geometry, final, goals))
    for motion in np.flatnonzero(failed):
        path = _follow(waypoints[motion:motion + 1], 10 * _TRACK_POINTS)[0]
        stays = stays_in_joint_image(geometry, space, path[None], chosen[owner[motion:motion + 1]])[0]
        if stays and lost_at[motion] >= 0:
            stays = _stays_closer(geometry, space, path, lost_at[motion], chosen[owner[motion]])
        assert not stays, (starts[motion], waypoints[motion])
    return failed, kept


_CLOSER_STEPS = 10  # fine steps either side of where a track was lost, checked again
_CLOSER_POINTS = 200  # points per fine step there


def _stays_closer(geometry, space, path, lost_at, chosen):
    """Whether a path stays in its joint image when checked ``_CLOSER_POINTS`` times finer where its track was lost.

    A sliver of another component can be shorter than the fine step
    (measured: 0.002 joint units on the obtuse base, between two of 24 000
    points of a 48-unit motion).
    """
    low, high = max(lost_at - _CLOSER_STEPS, 0), min(lost_at + _CLOSER_STEPS, len(path) - 1)
    between = np.linspace(0.0, 1.0, _CLOSER_POINTS, endpoint=False)[None, :, None]
    closer = (path[low:high, None] + between * (path[low + 1:high + 1, None] - path[low:high, None])).reshape(-1, 3)
    refined = np.concatenate([path[:low], closer, path[high:]])
    return stays_in_joint_image(geometry, space, refined[None], chosen[None])[0]


# The seed at depth 7 runs with the default tests; the other four geometries (each a depth-7 build)
# under the acceptance marker.
_PROPERTY_GEOMETRIES = [pytest.param(WENGER_CHABLAT, id="seed")] + [
    pytest.param(geometry, id=name, marks=pytest.mark.acceptance)
    for name, geometry in (("second", SECOND), ("third", THIRD), ("wide_base", WIDE_BASE),
                           ("obtuse_base", OBTUSE_BASE))]


@pytest.mark.slow
@pytest.mark.parametrize("geometry", _PROPERTY_GEOMETRIES)
def test_joint_motions_inside_a_safe_region_keep_the_assembly_mode(geometry, shared_analysis):
    analysis = shared_analysis(geometry, 7)
    rng = np.random.default_rng(20261217)
    safe, space = analysis.safe_regions, analysis.joint_space
    starts, goals, waypoints, owner = _motions(analysis, rng, per_region=120)
    chosen = np.zeros((len(safe.membership), space.n_components), bool)
    rows, columns = np.nonzero(safe.membership)
    chosen[rows, analysis.regions.basic_component[columns]] = True
    inside = stays_in_joint_image(analysis.geometry, space, _follow(waypoints, _CHECK_POINTS), chosen[owner])
    inside = _first_of_each(owner, inside, 40)
    starts, goals, waypoints, owner = starts[inside], goals[inside], waypoints[inside], owner[inside]
    failed, _ = _motion_failures(analysis, starts, goals, waypoints, owner)
    assert failed.mean() < 0.02
    # Enough motions of each safe region, and some crossing folds between its components.
    per_region = np.bincount(owner, minlength=len(safe.membership))
    assert per_region.min() >= 5 and len(owner) >= 20 * len(safe.membership)
    crossing = np.array([len(set(space.component_of(path).tolist()) - {-1}) > 1
                         for path in _follow(waypoints, _CHECK_POINTS)])
    assert crossing.sum() >= 5


@pytest.mark.slow
@pytest.mark.parametrize("geometry", _PROPERTY_GEOMETRIES)
def test_joint_motions_across_a_fold_inside_a_safe_region_keep_the_assembly_mode(geometry, shared_analysis):
    """Motions that cross a fold between two components of a safe region (issue 22, point 5).

    A fold patch the gluing missed breaks exactly these: a region continues
    across it into a sheet the safe region did not choose.
    """
    analysis = shared_analysis(geometry, 7)
    rng = np.random.default_rng(20261224)
    starts, goals, waypoints, owner = _fold_motions(analysis, rng, per_region=60)
    failed, kept = _motion_failures(analysis, starts, goals, waypoints, owner)
    owner = owner[kept]
    multi = np.flatnonzero([len(set(analysis.regions.basic_component[row].tolist())) >= 2
                            for row in analysis.safe_regions.membership])
    print(f"\n{len(owner)} motions across a fold in {len(np.unique(owner))} of {len(multi)} safe regions over "
          f"several components; {int(failed.sum())} failed")
    assert failed.mean() < 0.02
    # Every safe region over several components has motions across its folds.
    assert np.bincount(owner, minlength=len(analysis.safe_regions.membership))[multi].min() >= 5


def _stays_by_loop(analysis, path, components):
    """The joint-image check, one stretch of constant FK count at a time."""
    count = forward_kinematics(analysis.geometry, path).valid.sum(axis=1)
    component = analysis.joint_space.component_of(path)
    cuts = np.concatenate([[0], np.nonzero(np.diff(count))[0] + 1, [len(path)]])
    for begin, end in zip(cuts[:-1], cuts[1:]):
        named = set(component[begin:end].tolist()) - {-1}
        if len(named) != 1 or not named <= set(components):
            return False
    return True


@pytest.mark.slow
def test_the_joint_image_check_against_a_loop(seed_analysis_depth7):
    rng = np.random.default_rng(11)
    geometry, space = seed_analysis_depth7.geometry, seed_analysis_depth7.joint_space
    ends = geometry.rho_min + rng.random((60, 2, 3)) * (geometry.rho_max - geometry.rho_min)
    # Short segments, so that some stay inside and some cross a fold or two.
    ends[:, 1] = ends[:, 0] + (ends[:, 1] - ends[:, 0]) * rng.uniform(0.02, 0.3, (60, 1))
    paths = ends[:, :1] + np.linspace(0, 1, 150)[None, :, None] * (ends[:, 1:] - ends[:, :1])
    chosen = rng.random((60, space.n_components)) < 0.6
    got = stays_in_joint_image(geometry, space, paths, chosen)
    expected = [_stays_by_loop(seed_analysis_depth7, path, np.nonzero(row)[0]) for path, row in zip(paths, chosen)]
    assert got.tolist() == expected
    assert 5 <= got.sum() <= 55
    with pytest.raises(ValueError, match="paths must have shape"):
        stays_in_joint_image(geometry, space, paths[0], chosen)
    with pytest.raises(ValueError, match="chosen must have shape"):
        stays_in_joint_image(geometry, space, paths, chosen[:, :2])
