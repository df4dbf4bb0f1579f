"""Short straight joint segments through points all along the boundary of a joint space's marked image.

Used by the fold walk (tests/octree_store/test_gluing_walk.py) and by the
safe regions' motions across a fold (tests/octree_store/test_safe_regions.py):
the segments cross the folds where they are, whatever the gluing's rays saw.
"""
import numpy as np

_TOWARD_VOXELS = 4


def boundary_segments(analysis, rng, walks, voxels, components=None, toward=None, faces=None):
    """Segments in random directions through points drawn on the marked image's boundary, uniformly by area.

    The points are drawn on the faces between an unmarked leaf of the joint
    octree and a marked one, with probability by face area, jittered by up
    to a voxel; each segment passes through its point at a uniform place
    along it.

    Parameters
    ----------
    analysis : Analysis
    rng : numpy.random.Generator
    walks : int
    voxels : float or array, shape (walks,)
        Length of each segment, in joint voxels of the analysis' depth.
    components : array of int, optional
        Only faces whose unmarked leaf lies in one of these basic components.
    toward : array of int, optional
        Only faces across which one of these components lies within
        ``_TOWARD_VOXELS`` voxels along the face's normal (a small shared
        boundary is then found however large the components' other ones).
    faces : tuple, optional
        :func:`image_faces` of the analysis, when several calls share them.

    Returns
    -------
    start, end : array, shape (walks, 3)
        Empty when no face qualifies.
    """
    tree, component = analysis.joint_space.tree, analysis.joint_space.component
    pairs, axis, area = faces if faces is not None else image_faces(analysis)
    if components is not None:
        marked = component < 0
        unmarked = np.where(marked[pairs[:, 0]], pairs[:, 1], pairs[:, 0])
        mine = np.isin(component[unmarked], components)
        pairs, axis, area = pairs[mine], axis[mine], area[mine]
    if toward is not None:
        pairs, axis, area = _faces_toward(analysis, pairs, axis, area, toward)
    if not len(pairs):
        return np.zeros((0, 3)), np.zeros((0, 3))
    face = rng.choice(len(pairs), walks, p=area / area.sum())
    half = tree.half_sizes()
    first, second, normal = pairs[face, 0], pairs[face, 1], axis[face]
    smaller = np.where(half[first, 0] <= half[second, 0], first, second)
    other = np.where(smaller == first, second, first)
    rows = np.arange(walks)
    centres = tree.centers()
    toward = np.sign(centres[other, normal] - centres[smaller, normal])
    # The centre of the smaller leaf's face (across a periodic seam the point lands on the far side: rare, harmless).
    point = centres[smaller].copy()
    point[rows, normal] += toward * half[smaller, normal]
    low, high = analysis.geometry.joint_box()
    voxel = float(np.min((high - low) / 2**analysis.depth))
    point += rng.uniform(-voxel, voxel, point.shape)
    direction = rng.normal(size=point.shape)
    direction *= np.reshape(np.asarray(voxels, float) * voxel, (-1, 1)) / np.linalg.norm(direction, axis=1)[:, None]
    start = point - rng.random((walks, 1)) * direction
    return start, start + direction


def image_faces(analysis):
    """The faces between an unmarked leaf of the joint octree and a marked one: pairs (f, 2), axes (f,), areas (f,)."""
    tree, component = analysis.joint_space.tree, analysis.joint_space.component
    pairs, axis, area = tree.face_adjacency()
    marked = component < 0
    across = marked[pairs[:, 0]] != marked[pairs[:, 1]]
    return pairs[across], axis[across], area[across]


def _faces_toward(analysis, pairs, axis, area, toward):
    """The faces (pairs of leaves, axes, areas) beyond whose marked leaf one of ``toward`` lies along the normal."""
    tree, space = analysis.joint_space.tree, analysis.joint_space
    marked = space.component < 0
    band = np.where(marked[pairs[:, 0]], pairs[:, 0], pairs[:, 1])
    unmarked = np.where(marked[pairs[:, 0]], pairs[:, 1], pairs[:, 0])
    centres = tree.centers()
    rows = np.arange(len(pairs))
    low, high = analysis.geometry.joint_box()
    voxel = float(np.min((high - low) / 2**analysis.depth))
    normal = np.zeros((len(pairs), 3))
    normal[rows, axis] = np.sign(centres[band, axis] - centres[unmarked, axis]) * voxel
    near = np.zeros(len(pairs), bool)
    for step in range(1, _TOWARD_VOXELS + 1):
        near |= np.isin(space.component_of(centres[unmarked] + step * normal), toward)
    return pairs[near], axis[near], area[near]
