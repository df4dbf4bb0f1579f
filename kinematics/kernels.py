"""The compiled kernels that other packages call, and compiling them ahead.

:mod:`kinematics._kernels`, :mod:`kinematics._root_kernels` and
:mod:`kinematics._elbow_kernels` are this package's private kernel library
(:data:`KERNEL_MODULES`): only kinematics' own modules import them.  The
packages built on kinematics take what they need of it from here, under the
same names and signatures:

- :data:`JIT_OPTIONS` and :func:`in_row_chunks`: the numba options every
  kernel of the product compiles with (one set, so numba compiles the numpy
  functions the kernels call once), and the chunks of rows a ``nogil``
  kernel runs over on all cores;
- :func:`own_solutions` (which FK solution of its own joint vector each pose
  is), on arrays, unvalidated: the inner loop of validated callers.

The workspace octree's cell kernels are each family's, behind the model's
methods (:meth:`kinematics.Manipulator.cell_status`, ``cell_det_signs``...).

The kernels are compiled on first use and kept in numba's on-disk cache
(``cache=True``).  :func:`precompile` compiles, or loads, those whose
compiling a caller waits for longest, ahead of that caller;
:func:`compiled_kernels` says which kernels a piece of code compiled and
which it loaded from the cache.
"""
from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from types import ModuleType

import numpy as np
from numba.extending import is_jitted

from . import _elbow_kernels, _kernels, _root_kernels
from ._kernels import JIT_OPTIONS, in_row_chunks
from ._root_kernels import own_solutions
from .continuation import track_assembly_mode
from .forward import forward_kinematics, solution_counts
from .families import WENGER_CHABLAT
from .inverse import inverse_kinematics, sample_poses
from .tracking import straight_joint_paths

__all__ = ["JIT_OPTIONS", "KERNEL_MODULES", "PRECOMPILED", "compiled_kernels", "in_row_chunks", "own_solutions",
           "precompile", "sample_arguments"]

KERNEL_MODULES: tuple[ModuleType, ...] = (_kernels, _root_kernels, _elbow_kernels)
"""The modules of kinematics' compiled kernels: shared and 3-RPR, roots of E and FK, elbow families."""


def sample_arguments():
    """A few poses of the seed's workspace and their joint vectors, both shape (4, 3): arguments to compile with.

    Sampling them compiles the inverse kinematics' kernel.
    """
    poses = sample_poses(WENGER_CHABLAT, 4, np.random.default_rng(0))
    return poses, inverse_kinematics(WENGER_CHABLAT, poses)


def _own_solutions(poses, joints):
    fk = forward_kinematics(WENGER_CHABLAT, joints)
    own_solutions(fk.poses, fk.valid, poses)


# Each through the function a caller calls it from, so with a caller's argument types: one
# signature per kernel (tests/service/test_warmup.py checks it).
PRECOMPILED: dict[str, Callable[[np.ndarray, np.ndarray], object]] = {
    "forward_kinematics": lambda poses, joints: forward_kinematics(WENGER_CHABLAT, joints),
    "own_solutions": _own_solutions,
    "solution_counts": lambda poses, joints: solution_counts(WENGER_CHABLAT, joints),
    "track_assembly_mode": lambda poses, joints: track_assembly_mode(
        WENGER_CHABLAT, poses, straight_joint_paths(joints, joints + 0.01, 4)),
    "det_signs": lambda poses, joints: WENGER_CHABLAT.det_signs(poses),
}
"""What :func:`precompile` can compile, by the function whose kernels it compiles, in its default order.

The kernels a machine's first analysis build waits for longest: the
forward kinematics' (a dozen kernels, about ten seconds on one core), the
root counts', the continuation's and the sign of ``det A`` at poses.  The
workspace refinement's cell kernels are not among them: a build compiles
them in its first seconds, before another process could.
"""


@contextlib.contextmanager
def compiled_kernels(modules: Iterable[ModuleType]) -> Iterator[dict[str, str]]:
    """While the body runs, which kernels of ``modules`` it compiles and which it loads from numba's cache.

    Yields
    ------
    dict
        Filled when the body ends: ``"compiled"`` or ``"loaded"`` by the
        kernel's qualified name (``module.function``), for each kernel that
        gained a compiled version (numba's dispatcher statistics).
    """
    kernels = [kernel for module in modules for kernel in vars(module).values() if is_jitted(kernel)]
    before = [(sum(kernel.stats.cache_misses.values()), sum(kernel.stats.cache_hits.values())) for kernel in kernels]
    report: dict[str, str] = {}
    yield report
    for kernel, (misses, hits) in zip(kernels, before):
        name = f"{kernel.py_func.__module__}.{kernel.py_func.__qualname__}"
        if sum(kernel.stats.cache_misses.values()) > misses:
            report[name] = "compiled"
        elif sum(kernel.stats.cache_hits.values()) > hits:
            report[name] = "loaded"


def precompile(names: Sequence[str] = tuple(PRECOMPILED)) -> dict[str, str]:
    """Compile, or load from numba's cache, the kernels of some functions of kinematics, in the order given.

    Parameters
    ----------
    names : sequence of str
        Keys of :data:`PRECOMPILED`; all of them by default.

    Returns
    -------
    dict
        ``"compiled"`` or ``"loaded"`` by kernel (:func:`compiled_kernels`),
        function by function in the order given, the inverse kinematics'
        first; a kernel this process had compiled or loaded before is not
        listed.

    Raises
    ------
    ValueError
        For a name not in :data:`PRECOMPILED`.
    """
    unknown = [name for name in names if name not in PRECOMPILED]
    if unknown:
        raise ValueError(f"names: no kernels to precompile for {unknown}; known: {sorted(PRECOMPILED)}")
    with compiled_kernels(KERNEL_MODULES) as report:
        poses, joints = sample_arguments()
    for name in names:
        with compiled_kernels(KERNEL_MODULES) as compiled:
            PRECOMPILED[name](poses, joints)
        report.update(compiled)
    return report
