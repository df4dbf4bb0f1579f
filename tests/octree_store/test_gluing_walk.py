"""Every fold patch between two basic components is glued (issue 22, point 5, first half).

The oracle walks FK continuation across the folds independently of the
gluing's rays: short straight joint segments in random directions, from
uniform joint vectors and through points drawn all along the boundary the
marked image shares with the basic components (uniformly by area), kept
where the FK count changes exactly once along them (one fold) between
components of counts two apart.  Every FK solution at the start that lies
in a sheet of the start component is followed to the end
(``kinematics.track_assembly_mode``); where it arrives in a sheet of the end
component, in its aspect, the two sheets must be a glued pair.  A region
that holds two sheets (``several_sheets``, a small component's sheets the
labelling did not resolve) is no sheet, at either end: no safe region
chooses it (on the second geometry at version 8, sheet 2 crossed twice into
region 4, which holds two sheets of the small 6-solution component).  Before the
gluing accepted two single-fold votes whatever their share, the wide-base
geometry's regions 0 and 2 (aspect 0) crossed 45 times in such a walk at
depth 7 without being glued; before its rays were spread along every
boundary patch (version 8), the seed's regions 2 and 6 crossed 12 times.
"""
from collections import Counter

import numpy as np
import pytest

from kinematics import WENGER_CHABLAT, forward_kinematics, solution_counts, straight_joint_paths, track_assembly_mode
from boundary_walks import boundary_segments
from other_geometries import OBTUSE_BASE, SECOND, THIRD, WIDE_BASE

# Minutes of depth-7 builds and sampling: out of the README test command (pyproject.toml, markers).
pytestmark = pytest.mark.acceptance

WALKS = 60_000
BOUNDARY_WALKS = 30_000
SEGMENT_VOXELS = 6
COUNT_POINTS = 48
TRACK_POINTS = 200


def uniform_segments(analysis, rng, walks=WALKS):
    """Segments of ``SEGMENT_VOXELS`` voxels from uniform joint vectors, in random directions, shape (k, 3) twice."""
    low, high = analysis.geometry.joint_box()
    voxel = float(np.min((high - low) / 2**analysis.depth))
    start = low + rng.random((walks, 3)) * (high - low)
    direction = rng.normal(size=start.shape)
    return start, start + SEGMENT_VOXELS * voxel * direction / np.linalg.norm(direction, axis=1)[:, None]


def fold_crossings(analysis, start, end):
    """The pairs of sheets joined by FK continuation across one fold along some of the segments, with how often.

    Parameters
    ----------
    analysis : Analysis
    start, end : array, shape (k, 3)
        Straight joint segments.

    Returns
    -------
    crossed : Counter of (int, int)
        Sorted pairs of basic regions.
    segments : int
        The single-fold segments walked.
    """
    geometry, space, regions = analysis.geometry, analysis.joint_space, analysis.regions
    low, high = geometry.joint_box()
    inside = np.all((start >= low) & (start <= high) & (end >= low) & (end <= high), axis=1)
    start, end = start[inside], end[inside]
    first, last = space.component_of(start), space.component_of(end)
    solutions = space.solutions
    across = (first >= 0) & (last >= 0) & (np.abs(solutions[first] - solutions[np.maximum(last, 0)]) == 2)
    start, end, first, last = start[across], end[across], first[across], last[across]
    counts = solution_counts(geometry, straight_joint_paths(start, end, COUNT_POINTS).reshape(-1, 3))
    one_fold = np.count_nonzero(np.diff(counts.reshape(len(start), COUNT_POINTS), axis=1), axis=1) == 1
    start, end, first, last = start[one_fold], end[one_fold], first[one_fold], last[one_fold]

    fk = forward_kinematics(geometry, start)
    row, slot = np.nonzero(fk.valid)
    region = analysis.classify_arrays(fk.poses[row, slot], fk=fk.take(row))["basic_region"]
    usable = region >= 0
    usable[usable] &= (regions.sheet[region[usable]] & ~regions.several_sheets[region[usable]]
                       & (regions.basic_component[region[usable]] == first[row[usable]]))
    row, slot, region = row[usable], slot[usable], region[usable]
    tracking = track_assembly_mode(geometry, fk.poses[row, slot],
                                   straight_joint_paths(start[row], end[row], TRACK_POINTS))
    arrived = tracking.ok
    final = analysis.classify_arrays(tracking.final[arrived], fk=forward_kinematics(geometry, end[row[arrived]]))
    final_region = final["basic_region"]
    region = region[arrived]
    kept = final_region >= 0
    kept[kept] &= ((regions.basic_component[final_region[kept]] == last[row[arrived]][kept])
                   & (regions.aspect[final_region[kept]] == regions.aspect[region[kept]])
                   & regions.sheet[final_region[kept]] & ~regions.several_sheets[final_region[kept]])
    pairs = np.sort(np.stack([region[kept], final_region[kept]], axis=1), axis=1)
    return Counter(map(tuple, pairs.tolist())), len(start)


@pytest.mark.parametrize("geometry", [WENGER_CHABLAT, SECOND, THIRD, WIDE_BASE, OBTUSE_BASE],
                         ids=["seed", "second", "third", "wide_base", "obtuse_base"])
@pytest.mark.slow
def test_every_fold_crossing_is_glued(geometry, shared_analysis):
    analysis = shared_analysis(geometry, 7)
    rng = np.random.default_rng(4)
    glued = set(map(tuple, np.sort(analysis.glue, axis=1).tolist()))
    for name, segments in (("uniform", uniform_segments(analysis, rng)),
                           ("boundary", boundary_segments(analysis, rng, BOUNDARY_WALKS, SEGMENT_VOXELS))):
        crossed, segments = fold_crossings(analysis, *segments)
        missing = {pair: n for pair, n in crossed.items() if pair not in glued}
        print(f"\n{name}: {segments} single-fold segments, {sum(crossed.values())} crossings of {len(crossed)} "
              f"pairs; missing from the gluing: {missing}")
        assert segments >= 200 and len(crossed) >= 3
        assert not missing
