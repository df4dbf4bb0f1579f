"""The analysis's answers as frozen dataclasses: the summary, its verification, the labels of a pose.

These are the library's contract (docs/design.md section 4): the service's
schemas use them as they are, so the OpenAPI document shows every field, and
the store keeps a summary as the JSON of :meth:`Answer.to_dict`.

The JSON form is one rule for every answer, in :meth:`Answer.to_dict` and
:meth:`Answer.from_dict`: fields in declaration order, tuples as lists, and a
field whose default is ``None`` left out while it is ``None`` (``deepening``
exists only on a summary the deepening rule produced).  Fields that rows of
the current ``ALGORITHM_VERSION`` written before they existed lack take
their defaults when read back (``verified``, ``checks``, ``safe_regions``,
``contested_cells``).
"""
from __future__ import annotations

import dataclasses
import functools
import types
import typing
from typing import Any, Self, Union

import numpy as np

__all__ = ["Answer", "AspectSummary", "Check", "Covering", "Deepening", "DomainEnumeration", "DomainSummary",
           "DomainVerification", "Gluing", "Injectivity", "JointSpaceRegion", "JointSpaceSummary",
           "OctreeSummary", "PoseInfo", "SafeRegionSummary", "Summary", "Verification", "WorkspaceSummary"]

@typing.dataclass_transform(frozen_default=True, kw_only_default=True)
def _answer(cls):
    # A function, not an alias of dataclasses.dataclass(...), so that type checkers know what it makes.
    return dataclasses.dataclass(frozen=True, kw_only=True)(cls)


class Answer:
    """The JSON form shared by every answer."""

    # Set on every subclass by ``_answer``; declared so that ``dataclasses.fields(self)`` type-checks.
    __dataclass_fields__: typing.ClassVar[dict[str, dataclasses.Field[Any]]]

    # Read by pydantic where the service's schemas hold an answer: the
    # attribute docstrings below become the fields' descriptions.
    __pydantic_config__ = {"use_attribute_docstrings": True}

    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready form: nested answers as dicts, tuples as lists."""
        return {field.name: _to_json(getattr(self, field.name)) for field in dataclasses.fields(self)
                if not (field.default is None and getattr(self, field.name) is None)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Self:
        """The answer of a :meth:`to_dict` form; absent fields take their defaults."""
        kinds = _field_types(typing.cast(type, cls))  # mypy takes type[Self] for unhashable
        return cls(**{name: _from_json(kinds[name], value) for name, value in data.items()})


@functools.cache
def _field_types(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _to_json(value):
    if isinstance(value, Answer):
        return value.to_dict()
    if isinstance(value, tuple):
        return [_to_json(item) for item in value]
    return value


def _from_json(kind, value):
    if isinstance(kind, type) and issubclass(kind, Answer):
        return kind.from_dict(value)
    origin, arguments = typing.get_origin(kind), typing.get_args(kind)
    if origin is tuple:
        return tuple(_from_json(arguments[0], item) for item in value)
    if origin in (Union, types.UnionType) and value is not None:
        # Only ``X | None`` nests an answer; ``int | float`` is a plain number.
        present = [argument for argument in arguments if argument is not type(None)]
        return _from_json(present[0], value) if len(present) == 1 else value
    return value


Number = int | float
"""A figure that is a count for some checks and a rate for others."""


@_answer
class Check(Answer):
    """One check of the analysis against the kinematics (:mod:`octree_store.verify`)."""

    name: str
    value: Number
    """The measured figure."""
    limit: Number
    """The figure the check compares it with."""
    passed: bool
    detail: str
    """One sentence with the figures."""


@_answer
class Injectivity(Answer):
    """Uniform workspace poses in a domain that share it with a same-aspect FK sibling."""

    samples: int
    violations: int
    violation_rate: float
    unresolved_siblings: int
    """Poses of the domain whose sibling lies in no basic region."""
    unexplained: int
    """Violations that involve no boundary leaf."""
    self_found: bool
    """The forward kinematics found every sampled pose among its own solutions."""


@_answer
class Covering(Answer):
    """Uniform joint vectors a domain must cover that have not exactly one FK solution in it.

    A complete domain must cover its aspect's whole joint image (every joint vector with an FK solution in
    the aspect), a partial one the joint vectors over the basic components it holds.
    """

    samples: int
    """Joint vectors the domain must cover."""
    errors: int
    error_rate: float
    unexplained: int
    """Errors not attributable to the boundary or the marked singular image."""
    image_samples: int
    """Joint vectors of the aspect's joint image."""
    sampled_coverage: float
    """Share of them with an FK solution in the domain: the sampled counterpart of the domain's
    joint_coverage, the marked singular image included."""


@_answer
class DomainVerification(Answer):
    """The verification figures of one uniqueness domain."""

    injectivity: Injectivity
    covering: Covering
    passed: bool = False


@_answer
class Verification(Answer):
    """What :func:`octree_store.verify.verify_analysis` finds: its checks, and the figures of each domain."""

    checks: tuple[Check, ...]
    domains: tuple[DomainVerification, ...]

    @property
    def passed(self) -> bool:
        """Whether every check passed."""
        return all(check.passed for check in self.checks)


@_answer
class WorkspaceSummary(Answer):
    volume: float
    """Volume in (x, y, phi): length² · rad."""
    components: int
    """Connected components of the workspace."""
    dextrous: bool
    """Every orientation is reached somewhere."""
    component_volumes: tuple[float, ...]
    """Largest first."""


@_answer
class JointSpaceRegion(Answer):
    """The basic components of the joint space with one number of FK solutions."""

    solutions: int
    count: int
    volume: float
    """The components' unmarked leaves and their share of the marked set (sampled): an estimate."""
    unmarked_volume: float
    """The components' unmarked leaves alone: a lower bound."""


@_answer
class JointSpaceSummary(Answer):
    regions: tuple[JointSpaceRegion, ...]
    """By decreasing number of solutions."""
    leaves: int
    count_agreement: float
    """Smallest share of a basic component's samples whose FK count is the component's."""
    box_volume: float
    """The joint box: the regions' unmarked volumes plus ``marked_volume``."""
    marked_volume: float
    """The marked set: the leaves that may hold the singular image (and specks of no component)."""
    marked_share_sampled: float
    """Share of ``marked_volume`` whose samples the regions' volumes take (the rest is near no component of its
    FK count)."""


@_answer
class AspectSummary(Answer):
    id: int
    det_sign: int
    volume: float
    basic_regions: int
    associated_sets: tuple[int, ...]
    """Sheets over each basic component in this aspect, largest set first."""
    fragments: int
    """Basic regions left unjoined to a sheet."""
    max_solutions: int
    """Most FK solutions of one joint vector in this aspect."""
    uniqueness_domains: tuple[int, ...]


@_answer
class DomainSummary(Answer):
    id: int
    aspect: int
    volume: float
    basic_regions: tuple[int, ...]
    joint_coverage: float
    """Share, 0..1, of the aspect's reachable joint image (the basic components with FK solutions in the
    aspect, by joint-space volume; the marked singular image left out) over which the domain holds a basic
    region: the joint vectors with an FK solution in the domain."""
    complete: bool
    """The domain covers its aspect's whole reachable joint image, up to the marked singular image (the
    paper's uniqueness domain). False: a partial domain, which IK maps one-to-one onto only joint_coverage
    of it; the other joint vectors of the aspect have no FK solution in it."""
    verification: DomainVerification


@_answer
class SafeRegionSummary(Answer):
    """A safe region: a joint motion that stays in its joint image keeps the assembly mode."""

    id: int
    aspect: int
    basic_regions: tuple[int, ...]
    workspace_volume: float
    joint_volume: float


@_answer
class Gluing(Answer):
    """How the sheets were glued across the singular image and the fragments joined."""

    rays: int
    tracks: int
    arrived: int
    lost_at_singularity: int
    inconsistent: int
    edges: int
    merged_pieces: int
    rejected_votes: int
    fragments_joined: int
    fragments_ambiguous: int
    contested_cells: int = 0
    """Grown cells unlabelled because a same-aspect sibling lies in their own region."""
    fragments_below_resolution: int = 0
    """Unjoined fragments smaller than one workspace cell at the analysis depth, unlabelled (their poses take
    point labels)."""


@_answer
class DomainEnumeration(Answer):
    transversals: int
    """Connected transversals enumerated (at most one region per basic component, joined by glued pairs), of
    which the maximal ones are the domains."""
    domains: int
    capped: bool
    """The enumeration stopped at its cap."""


@_answer
class OctreeSummary(Answer):
    depth: int
    leaves: int
    boundary_leaves: int
    build_seconds: float


@_answer
class Deepening(Answer):
    """How the deepening rule chose the depth."""

    min_depth: int
    max_depth: int
    depths_tried: tuple[int, ...]


@_answer
class Summary(Answer):
    """The analysis Summary."""

    verified: bool = False
    """True only when every entry of checks passed."""
    checks: tuple[Check, ...] = ()
    workspace: WorkspaceSummary
    fk_max_solutions: int
    joint_space: JointSpaceSummary
    aspects: tuple[AspectSummary, ...]
    uniqueness_domains: tuple[DomainSummary, ...]
    safe_regions: tuple[SafeRegionSummary, ...] = ()
    gluing: Gluing
    domain_enumeration: DomainEnumeration
    octree: OctreeSummary
    deepening: Deepening | None = None
    """Only on an analysis registered without a depth, when the deepening rule tried several."""

    @property
    def failed_checks(self) -> tuple[Check, ...]:
        return tuple(check for check in self.checks if not check.passed)


@_answer
class PoseInfo(Answer):
    """The labels of one pose."""

    pose: tuple[float, float, float]
    in_workspace: bool
    joints: tuple[float, float, float]
    det_a: float
    component: int | None
    """Workspace component."""
    aspect: int | None
    basic_region: int | None
    uniqueness_domains: tuple[int, ...]
    partial_uniqueness_domains: tuple[int, ...]
    """Those of uniqueness_domains that are partial (summary.uniqueness_domains[d].complete false): IK maps
    such a domain one-to-one onto only part of its aspect's joint image (its joint_coverage), so some joint
    vectors reachable in the aspect have no FK solution in it."""
    safe_regions: tuple[int, ...]
    """Safe regions holding the pose (ids into the summary's safe_regions): within one, a joint motion that
    stays in its joint image keeps the assembly mode, so a straight joint motion to another pose of the
    same safe region, if it stays there, arrives."""
    on_boundary: bool
    """On a surface between regions at this resolution."""

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], i: int) -> PoseInfo:
        """Pose ``i`` of :meth:`Analysis.classify_arrays` output (arrays of shape (n, ...))."""
        def optional(name):
            value = int(arrays[name][i])
            return value if value >= 0 else None

        return cls(pose=tuple(arrays["pose"][i].tolist()), in_workspace=bool(arrays["in_workspace"][i]),
                   joints=tuple(arrays["joints"][i].tolist()), det_a=float(arrays["det_a"][i]),
                   component=optional("component"), aspect=optional("aspect"),
                   basic_region=optional("basic_region"),
                   uniqueness_domains=tuple(np.nonzero(arrays["domains"][i])[0].tolist()),
                   partial_uniqueness_domains=tuple(np.nonzero(arrays["partial_domains"][i])[0].tolist()),
                   safe_regions=tuple(np.nonzero(arrays["safe_regions"][i])[0].tolist()),
                   on_boundary=bool(arrays["on_boundary"][i]))
