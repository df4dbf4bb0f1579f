"""Linear octree over a 3-D box whose axes may be periodic.

A linear octree stores only the leaves of an octree. A leaf is given by its
level ``l`` and integer coordinates ``c`` with ``0 <= c < 2**l`` per axis and
covers the half-open box ``lower + (upper - lower) * [c, c + 1) / 2**l``.
Leaves are kept sorted by their Morton key, so that point location is a
binary search over the keys.
"""
import math
import operator

import numpy as np

from . import _kernels as kernels

MAX_DEPTH_LIMIT = 20
"""Deepest supported level: 3 * 20 interleaved bits fit an int64 key."""

# Child j of a leaf is offset by bit i of j along axis i. Axis 0 takes the
# lowest interleaved bit, so children 0..7 are in Morton order and the key of
# child j is the parent's key + j * 8**(max_depth - level - 1).
_CHILD_OFFSETS = (np.arange(8)[:, np.newaxis] >> np.arange(3)) & 1

_ARRAY_NAMES = ("lower", "upper", "periodic", "max_depth", "levels", "coords")


def _as_index(value, name):
    try:
        return operator.index(value)
    except TypeError:
        raise ValueError(f"{name} must be an integer") from None


def _check_box(lower, upper, periodic, max_depth):
    lower = np.array(lower, dtype=float)
    upper = np.array(upper, dtype=float)
    periodic = np.array(periodic, dtype=bool)
    if lower.shape != (3,) or upper.shape != (3,) or periodic.shape != (3,):
        raise ValueError("lower, upper and periodic must have shape (3,)")
    if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
        raise ValueError("box bounds must be finite")
    if np.any(upper <= lower):
        raise ValueError("upper must exceed lower on every axis")
    max_depth = _as_index(max_depth, "max_depth")
    if not 0 <= max_depth <= MAX_DEPTH_LIMIT:
        raise ValueError(f"max_depth must be in [0, {MAX_DEPTH_LIMIT}]")
    return lower, upper, periodic, max_depth


def _key_spans(levels, max_depth):
    """Key range length 8**(max_depth - level) of leaves, shape (m,)."""
    return np.left_shift(np.int64(1),
                         3 * (max_depth - levels.astype(np.int64)))


def _as_int_array(values, name):
    values = np.asarray(values)
    # An empty list arrives as float64; it carries no value to misread.
    if values.size and not np.issubdtype(values.dtype, np.integer):
        raise ValueError(f"{name} must be integers")
    # No copy of an int64 array: the tree keeps copies sorted by key, not the arrays given.
    return np.require(values, np.int64, ("C", "W"))


class LinearOctree:
    """Immutable linear octree: the leaves of an octree over a box.

    Parameters
    ----------
    lower : array-like, shape (3,)
        Lower corner of the box.

    upper : array-like, shape (3,)
        Upper corner of the box, greater than `lower` on every axis.

    levels : array-like, shape (m,)
        Level of each leaf, in ``[0, max_depth]``.

    coords : array-like, shape (m, 3)
        Integer coordinates of each leaf at its level, in ``[0, 2**level)``.

    periodic : array-like, shape (3,), optional (default: no periodic axis)
        Whether each axis wraps around, ``upper`` being identified with
        ``lower``.

    max_depth : int
        Deepest level a leaf may have, at most 20.

    Notes
    -----
    Leaves are stored sorted by Morton key, so their order may differ from
    the input order. The constructor does not require the leaves to tile the
    box; see :meth:`check_tiling`. Queries on a tree that does not tile the
    box are well-defined only where leaves do not overlap.
    """

    __slots__ = (
        "_lower", "_upper", "_periodic", "_max_depth", "_levels", "_coords",
        "_keys", "_directory", "_volumes",
    )

    def __init__(self, lower, upper, levels, coords, *,
                 periodic=(False, False, False), max_depth):
        lower, upper, periodic, max_depth = _check_box(
            lower, upper, periodic, max_depth)
        levels = _as_int_array(levels, "levels")
        coords = _as_int_array(coords, "coords")
        if levels.ndim != 1:
            raise ValueError("levels must have shape (m,)")
        if coords.shape != (len(levels), 3):
            raise ValueError("coords must have shape (m, 3)")
        if np.any(levels < 0) or np.any(levels > max_depth):
            raise ValueError("levels must be in [0, max_depth]")
        if np.any(coords < 0) or np.any(
                coords >= np.left_shift(1, levels)[:, np.newaxis]):
            raise ValueError("coords must be in [0, 2**level)")
        keys = kernels.finest_keys(levels, coords, max_depth)
        order = np.argsort(keys, kind="stable")
        self._set_fields(lower, upper, periodic, max_depth,
                         levels[order], coords[order], keys[order])

    def _set_fields(self, lower, upper, periodic, max_depth, levels, coords,
                    keys):
        arrays = (lower, upper, periodic, levels.astype(np.uint8), coords,
                  keys)
        for array in arrays:
            array.flags.writeable = False
        (self._lower, self._upper, self._periodic, self._levels,
         self._coords, self._keys) = arrays
        self._max_depth = max_depth
        self._directory = self._volumes = None

    def _derive(self, levels, coords, keys):
        """Tree on the same box from leaves already sorted by key."""
        tree = object.__new__(type(self))
        tree._set_fields(self._lower, self._upper, self._periodic,
                         self._max_depth, levels, coords, keys)
        return tree

    @classmethod
    def uniform(cls, lower, upper, depth, *, periodic=(False, False, False),
                max_depth):
        """Tree whose leaves are all 8**depth cells of one level.

        Parameters
        ----------
        lower : array-like, shape (3,)
            Lower corner of the box.

        upper : array-like, shape (3,)
            Upper corner of the box.

        depth : int
            Level of every leaf, in ``[0, max_depth]``.

        periodic : array-like, shape (3,), optional
            Whether each axis wraps around.

        max_depth : int
            Deepest level a leaf may have, at most 20.

        Returns
        -------
        tree : LinearOctree
            Tree with 8**depth leaves.
        """
        tree = cls(lower, upper, [0], [[0, 0, 0]], periodic=periodic,
                   max_depth=max_depth)
        depth = _as_index(depth, "depth")
        if not 0 <= depth <= tree.max_depth:
            raise ValueError("depth must be in [0, max_depth]")
        for _ in range(depth):
            tree, _ = tree.refine(np.ones(tree.n_leaves, dtype=bool))
        return tree

    @property
    def lower(self):
        """Lower corner of the box, array, shape (3,)."""
        return self._lower

    @property
    def upper(self):
        """Upper corner of the box, array, shape (3,)."""
        return self._upper

    @property
    def periodic(self):
        """Whether each axis wraps around, array, shape (3,), dtype bool."""
        return self._periodic

    @property
    def max_depth(self):
        """Deepest level a leaf may have, int."""
        return self._max_depth

    @property
    def levels(self):
        """Level of each leaf, array, shape (m,), dtype uint8."""
        return self._levels

    @property
    def coords(self):
        """Integer coordinates of each leaf at its level, array, shape (m, 3),
        dtype int64."""
        return self._coords

    @property
    def directory(self) -> tuple[np.ndarray, int]:
        """Where the leaves of each cell of a coarse level start, for the searches by key.

        Returns
        -------
        first : array of int64, shape (8**l + 1,)
            Index of the first leaf whose key is at least ``c << shift``,
            for each cell ``c`` of level ``l``, and the number of leaves.
        shift : int
            ``3 * (max_depth - l)``; level ``l`` has at most as many cells as
            there are leaves, so a key's search starts among a few leaves.
        """
        if self._directory is None:
            level = min(self._max_depth, max(1, int(math.log(max(len(self._keys), 8), 8))))
            shift = 3 * (self._max_depth - level)
            first = np.searchsorted(self._keys, np.arange(8**level + 1, dtype=np.int64) << shift)
            first.flags.writeable = False
            self._directory = (first, shift)
        return self._directory

    @property
    def keys(self):
        """Morton key of each leaf's lowest corner at max_depth, array,
        shape (m,), dtype int64, increasing."""
        return self._keys

    @property
    def n_leaves(self):
        """Number of leaves m, int."""
        return len(self._levels)

    def _spans(self):
        """Number of finest cells in each leaf, i.e. its key range length."""
        return _key_spans(self._levels, self._max_depth)

    def _physical(self, unit):
        """Map unit-cube coordinates, shape (..., 3), into the box."""
        return self._lower + (self._upper - self._lower) * unit

    def centers(self, index=slice(None)):
        """Centre of each leaf.

        Parameters
        ----------
        index : array of int, shape (k,), or slice, optional
            The leaves wanted (default all), so that a few of a large tree
            cost only their own share.

        Returns
        -------
        centers : array, shape (k, 3)
        """
        # One pass over the leaves, without the four (k, 3) temporaries of
        # the numpy formulation: whole-tree centres are asked for a dozen times a build.
        leaves = np.arange(self.n_leaves)[index] if isinstance(index, slice) else np.asarray(index)
        if leaves.dtype == bool:
            leaves = np.flatnonzero(leaves)
        # One dtype and layout, one compiled signature.
        leaves = np.require(leaves, np.int64, ("C", "W"))
        return kernels.leaf_centres(self._lower, self._upper, self._levels, self._coords, leaves)

    def half_sizes(self, index=slice(None)):
        """Half of each leaf's edge length per axis.

        Parameters
        ----------
        index : array of int, shape (k,), or slice, optional
            The leaves wanted (default all).

        Returns
        -------
        half_sizes : array, shape (k, 3)
        """
        scale = np.ldexp(0.5, -self._levels[index].astype(np.int64))
        return (self._upper - self._lower) * scale[:, np.newaxis]

    def volumes(self):
        """Volume of each leaf.

        Returns
        -------
        volumes : array, shape (m,)
            Read-only: computed once per tree (a build asks for them a
            dozen times).
        """
        if self._volumes is None:
            self._volumes = np.prod(self._upper - self._lower) * np.ldexp(
                1.0, -3 * self._levels.astype(np.int64))
            self._volumes.flags.writeable = False
        return self._volumes

    def corners(self):
        """Eight corners of each leaf.

        Returns
        -------
        corners : array, shape (m, 8, 3)
            Corner j is offset towards the upper side along axis i iff bit i
            of j is set.
        """
        exponents = -self._levels.astype(np.int64)[:, np.newaxis, np.newaxis]
        return self._physical(np.ldexp(
            self._coords[:, np.newaxis] + _CHILD_OFFSETS, exponents))

    def refine(self, mask):
        """Replace leaves by their eight children.

        Parameters
        ----------
        mask : array-like, shape (m,), dtype bool
            Leaves to split; none of them may be at max_depth.

        Returns
        -------
        tree : LinearOctree
            Refined tree with m_new = m + 7 * mask.sum() leaves.

        parent : array, shape (m_new,), dtype int64
            Index in this tree of the leaf each new leaf is or came from.
        """
        mask = np.asarray(mask)
        if mask.dtype != bool or mask.shape != (self.n_leaves,):
            raise ValueError("mask must be a boolean array of shape (m,)")
        if np.any(self._levels[mask] >= self._max_depth):
            raise ValueError("cannot refine a leaf at max_depth")
        levels, coords, keys, parent = kernels.refine_leaves(self._levels, self._coords, self._keys, mask,
                                                             self._max_depth)
        return self._derive(levels, coords, keys), parent

    def locate(self, points):
        """Index of the leaf containing each point.

        Parameters
        ----------
        points : array-like, shape (k, 3)
            Points in physical coordinates. On a periodic axis a value v is
            taken as ``lower + (v - lower) mod (upper - lower)``; on other
            axes the box is closed, the upper face belonging to the last
            cell.

        Returns
        -------
        indices : array, shape (k,), dtype int64
            Leaf index, or -1 for points outside the box on a non-periodic
            axis, points with a NaN or infinite periodic coordinate, and
            points in no leaf.
        """
        points = np.asarray(points, dtype=float)
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError("points must have shape (k, 3)")
        # One memory layout, one compiled signature.
        return kernels.locate_points(self._lower, self._upper, self._periodic,
                                     self._keys, self._levels,
                                     self._max_depth, *self.directory,
                                     np.ascontiguousarray(points))

    def march(self, starts, steps, label, count):
        """March rays in equal steps to their first sample in a labelled leaf.

        Parameters
        ----------
        starts, steps : array, shape (k, 3)
            Ray ``k`` is sampled at ``starts[k] + j * steps[k]``, ``j = 1..count``,
            the floats of that expression in numpy.
        label : array of int, shape (m,)
            Per leaf, -1 where a ray marches on.
        count : int
            Samples per ray at most.

        Returns
        -------
        found : array of int64, shape (k,)
            ``j - 1`` of the first sample in a leaf of label ``>= 0``, -1 where none was met.
        hit : array of int64, shape (k,)
            That label, -1 where none was met.
        """
        return kernels.march_rays(self._lower, self._upper, self._periodic, self._keys, self._levels,
                                  self._max_depth, *self.directory, np.ascontiguousarray(starts, dtype=float),
                                  np.ascontiguousarray(steps, dtype=float), np.ascontiguousarray(label, np.int64),
                                  int(count))

    def walk_segments(self, starts, ends, count, code, verdict):
        """Walk straight segments through the leaves, each up to its first sample in a refused leaf.

        Parameters
        ----------
        starts, ends : array, shape (k, 3)
        count : array of int64, shape (k,)
            Segment ``k`` is sampled at ``starts[k] + (j / count[k]) * (ends[k] - starts[k])``,
            ``j = 0..count[k]``, the floats of that expression in numpy.
        code : array of int, shape (m,)
            Per leaf, an index into ``verdict``.
        verdict : array of int8
            ``verdict[code[leaf]]``: 0 refuses a segment with a sample in the
            leaf, 1 accepts the sample, 2 leaves it to the caller.  A sample
            in no leaf refuses.

        Returns
        -------
        refused : array of bool, shape (k,)
        checks : array of int64, shape (c,)
            The segment of each sample left to the caller (of segments not refused).
        points : array, shape (c, 3)
            Those samples.
        """
        return kernels.walk_segments(self._lower, self._upper, self._periodic, self._keys, self._levels,
                                     self._max_depth, *self.directory, np.ascontiguousarray(starts, dtype=float),
                                     np.ascontiguousarray(ends, dtype=float), np.ascontiguousarray(count, np.int64),
                                     code, verdict)

    def face_adjacency(self):
        """Pairs of leaves sharing a face patch of positive area.

        Returns
        -------
        pairs : array, shape (e, 2), dtype int64
            Leaf indices, each pair once, ``pairs[:, 0] < pairs[:, 1]``,
            sorted lexicographically. Pairs across the seam of a periodic
            axis are included; a leaf spanning a whole periodic axis is not
            paired with itself.

        axis : array, shape (e,), dtype int8
            Axis normal to the shared face.

        contact_area : array, shape (e,)
            Area of the shared face, that of the smaller leaf's face. Two
            leaves of a periodic axis split in two halves touch on both
            sides; their two patches are summed.
        """
        if self.n_leaves >= 2**31:
            raise ValueError("face adjacency needs fewer than 2**31 leaves")
        size = self._upper - self._lower
        face_units = np.array([size[1] * size[2], size[0] * size[2], size[0] * size[1]])
        return kernels.face_pairs(self._keys, self._levels, self._coords,
                                  self._max_depth, self._periodic, face_units)

    def check_tiling(self):
        """Whether the leaves tile the box exactly.

        Returns
        -------
        tiles : bool
            True iff the leaves' key ranges are disjoint and cover
            ``[0, 8**max_depth)``, i.e. no two leaves overlap and their
            volumes sum to the box volume.
        """
        if self.n_leaves == 0:
            return False
        ends = self._keys + self._spans()
        return bool(self._keys[0] == 0
                    and ends[-1] == 8 ** self._max_depth
                    and np.array_equal(ends[:-1], self._keys[1:]))

    def to_arrays(self):
        """Plain numeric arrays describing the tree.

        Returns
        -------
        arrays : dict of str to array
            ``lower`` (3,) float64, ``upper`` (3,) float64, ``periodic`` (3,)
            bool, ``max_depth`` () int64, ``levels`` (m,) uint8, ``coords``
            (m, 3) int64; storable with ``np.save(allow_pickle=False)``.
        """
        return {
            "lower": self._lower.copy(),
            "upper": self._upper.copy(),
            "periodic": self._periodic.copy(),
            "max_depth": np.array(self._max_depth, dtype=np.int64),
            "levels": self._levels.copy(),
            "coords": self._coords.copy(),
        }

    @classmethod
    def from_arrays(cls, arrays):
        """Tree from the output of :meth:`to_arrays`.

        Parameters
        ----------
        arrays : mapping of str to array
            Must hold the arrays named by :meth:`to_arrays`; other entries
            are ignored.

        Returns
        -------
        tree : LinearOctree
        """
        missing = [name for name in _ARRAY_NAMES if name not in arrays]
        if missing:
            raise ValueError(f"missing arrays: {', '.join(missing)}")
        return cls(arrays["lower"], arrays["upper"], arrays["levels"],
                   arrays["coords"], periodic=arrays["periodic"],
                   max_depth=arrays["max_depth"])
