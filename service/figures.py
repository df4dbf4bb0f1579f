"""PNG figures of an analysis: workspace, singular surface, aspects, regions, domains, paths.

Every figure is drawn from a loaded :class:`~octree_store.analysis.Analysis`
with matplotlib's object-oriented API (a fresh ``Figure`` per call, Agg
canvas, no pyplot state), so the server can render from worker threads.

3-D views resample the octree labels on a regular grid (one vectorised
:meth:`LinearOctree.locate` call) and draw each labelled solid as a shaded
isosurface of its smoothed indicator (marching cubes, below).  Given
``phi``, the space figures draw the ``(x, y)`` section at that orientation
instead, at a finer resolution.

:data:`FIGURES` maps each figure name to its :class:`FigureSpec`; adding a
figure is one more entry there.  :func:`render` validates the parameters
(:class:`FigureParameterError`, a ``ValueError`` naming the parameter) and
returns the PNG bytes.
"""
from __future__ import annotations

import io
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import MaxNLocator
from mpl_toolkits.mplot3d.art3d import Poly3DCollection
from PIL import Image
from scipy import ndimage
from skimage.measure import marching_cubes

from kinematics import (forward_kinematics, inverse_kinematics, joint_slice, normalized_det_a, within_limits,
                        wrap_angle)
from octree_store.analysis import Analysis
from octree_store.planning import plan

from .resampling import centred_axis, locate_grid, space_grid, workspace_extent, workspace_grid

__all__ = ["FIGURES", "FigureParameterError", "FigureSpec", "default_path_poses", "figure_files",
           "isosurface", "parse_params", "render", "to_png"]

DPI = 100
GRID_3D = 48
"""Grid nodes per axis of the 3-D views (the workspace, and the joint space)."""
GRID_SLICE = 360
"""Grid nodes per axis of an (x, y) section."""
_SHADES = 12             # distinct shading levels of a surface
_SMOOTHING = 0.7          # Gaussian sigma, in grid cells, applied to an indicator before its isosurface
_LIGHT = np.array([0.35, -0.55, 0.75]) / np.linalg.norm([0.35, -0.55, 0.75])
_OUTSIDE_COLOUR = (0.94, 0.94, 0.94, 1.0)   # sections: the box outside the workspace
_BAND_COLOUR = (0.55, 0.55, 0.55, 1.0)      # sections: boundary leaves (on a surface, no region label)
_OTHER_COLOUR = (0.82, 0.82, 0.82, 1.0)     # sections: the workspace outside the aspect shown
WORKSPACE_COLOUR = (0.16, 0.42, 0.75, 1.0)
ASPECT_COLOURS = ("#2a6fbf", "#e07b28", "#3a9a4a", "#b0413e")
_COMPONENT_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2",
                      "#17becf", "#bcbd22", "#7f7f7f")
_LENGTH = "length units"


class FigureParameterError(ValueError):
    """A figure parameter is missing, malformed or does not apply; ``param`` names it."""

    def __init__(self, param: str, message: str):
        super().__init__(f"{param}: {message}")
        self.param = param


# --------------------------------------------------------------------------
# Isosurfaces.

def isosurface(values, axes, level=0.5):
    """Triangles of the surface ``values == level`` (marching cubes, Lorensen's cases).

    Parameters
    ----------
    values : array, shape (nx, ny, nz)
        A scalar field at the nodes of a rectilinear grid, each ``n >= 2``.
    axes : sequence of 3 arrays, shapes (nx,), (ny,), (nz,)
        Node coordinates along each axis, increasing.
    level : float

    Returns
    -------
    triangles : array, shape (t, 3, 3)
        Vertices of each triangle, linearly interpolated along the grid
        edges; each wound so that its right-hand normal points to where
        ``values`` exceed ``level``.  A surface the field encloses is closed.
    """
    field = np.asarray(values, dtype=float)
    if field.ndim != 3 or min(field.shape) < 2 or [len(a) for a in axes] != list(field.shape):
        raise ValueError("isosurface: values must be 3-D, at least 2 nodes per axis, one axis array per dimension")
    if not field.min() <= level < field.max():
        return np.empty((0, 3, 3))
    # Lorensen's cases keep two sheets touching across an ambiguous cube face
    # apart (Lewiner's join them by an edge of four faces): closed stays closed.
    index_vertices, faces, _, _ = marching_cubes(field, level, method="lorensen", allow_degenerate=False)
    # Vertices lie on grid edges, so interpolating each index coordinate
    # along its axis is the linear interpolation along the edge.
    vertices = np.column_stack([np.interp(index_vertices[:, a], np.arange(len(axes[a])), axes[a])
                                for a in range(3)])
    return vertices[faces]


def _shade(triangles, colour, scale):
    """Lambert shading of each triangle (two-sided), RGBA array of shape (t, 4)."""
    edges = (triangles[:, 1:] - triangles[:, :1]) / scale
    normal = np.cross(edges[:, 0], edges[:, 1])
    norm = np.linalg.norm(normal, axis=1)
    cosine = np.abs(normal @ _LIGHT) / np.where(norm > 0, norm, 1.0)
    rgba = np.tile(to_rgba(colour), (len(triangles), 1))
    # A few discrete shades read as well as a continuum and keep the PNG small.
    shade = 0.35 + 0.65 * np.round(cosine * _SHADES) / _SHADES
    rgba[:, :3] *= shade[:, None]
    return rgba


# --------------------------------------------------------------------------
# Resampling (see service.resampling).

def _slice_grid(analysis, phi):
    return workspace_grid(analysis, GRID_SLICE, [phi])


def _solid(indicator, axes, periodic_axis=None):
    """Isosurface of a boolean volume, smoothed, closed by a zero layer beyond every side.

    Returns
    -------
    triangles : array, shape (t, 3, 3)
        Wound so that their right-hand normals point out of the volume.
    """
    modes = ["nearest"] * 3
    if periodic_axis is not None:
        modes[periodic_axis] = "wrap"
    smooth = ndimage.gaussian_filter(indicator.astype(float), _SMOOTHING, mode=modes)
    padded_axes = [np.concatenate([[a[0] - (a[1] - a[0])], a, [a[-1] + (a[-1] - a[-2])]]) for a in axes]
    # isosurface winds towards the inside, where the indicator exceeds 0.5.
    return isosurface(np.pad(smooth, 1), padded_axes)[:, ::-1]


# --------------------------------------------------------------------------
# Drawing.

def _new_figure(size):
    return Figure(figsize=(size[0] / DPI, size[1] / DPI), dpi=DPI)


def to_png(figure):
    """PNG bytes of a figure, in a 256-colour palette (a third of the size, no visible loss)."""
    canvas = FigureCanvasAgg(figure)
    canvas.draw()
    image = Image.fromarray(np.asarray(canvas.buffer_rgba())[:, :, :3])
    buffer = io.BytesIO()
    # zlib's default level: optimize=True (level 9) took 70-130 ms a figure,
    # five to seven times as long, for files 5-8 % smaller.
    image.quantize(colors=256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE).save(
        buffer, format="png", compress_level=6)
    return buffer.getvalue()


def _titles(figure, name, analysis, what):
    figure.suptitle(f"{name}: {what}", fontsize=13, fontweight="bold")
    figure.text(0.5, 0.925, f"{analysis.geometry.describe()}; octree depth {analysis.depth}",
                ha="center", fontsize=8.5, color="0.3")


def _joint_label(geometry, axis):
    """The label of joint axis ``axis`` (1-based): ``"ρ1 (length units)"``, ``"θ2 (rad)"``."""
    return f"{geometry.joint_glyph}{axis} ({'rad' if geometry.joint_is_angle else _LENGTH})"


def _axes_3d(figure, position, extent, title):
    ax = figure.add_subplot(*position, projection="3d", computed_zorder=False)
    ax.set_xlim(*extent[0])
    ax.set_ylim(*extent[1])
    ax.set_zlim(*extent[2])
    ax.set_box_aspect((1, 1, 0.85))
    ax.view_init(elev=24, azim=-58)
    ax.set_title(title, fontsize=10)
    return ax


def _workspace_axes_3d(figure, position, grid, title, small=False):
    return _pose_axes_3d(figure, position, [(a[0], a[-1]) for a in grid.axes[:2]], title, small)


def _pose_axes_3d(figure, position, xy_extent, title, small=False):
    """3-D axes over (x, y, φ), φ ticks in fractions of π."""
    ax = _axes_3d(figure, position, [*xy_extent, (-np.pi, np.pi)], title)
    unit = "" if small else f" ({_LENGTH})"
    ax.set_xlabel(f"x{unit}", fontsize=8, labelpad=-4 if small else 4)
    ax.set_ylabel(f"y{unit}", fontsize=8, labelpad=-4 if small else 4)
    ax.set_zlabel("φ (rad)", fontsize=8, labelpad=-4 if small else 4)
    if small:
        # A small panel has room for about three labels an axis (seven run
        # together), and mplot3d's drawing time grows with the ticks.  Steps
        # of 1.5 and 3 let the outer ticks, whose grid lines outline the box,
        # stay near the limits.
        for axis in (ax.xaxis, ax.yaxis):
            axis.set_major_locator(MaxNLocator(3, steps=[1, 1.5, 3, 5, 10]))
        ax.set_zticks([-np.pi, 0, np.pi], ["-π", "0", "π"])
        ax.tick_params(labelsize=5, pad=-2)
    else:
        ax.set_zticks([-np.pi, -np.pi / 2, 0, np.pi / 2, np.pi], ["-π", "-π/2", "0", "π/2", "π"])
        ax.tick_params(labelsize=7)
    return ax


def _joint_axes_3d(figure, position, geometry, title):
    """3-D axes over the joint space (q1, q2, q3) within the limits."""
    ax = _axes_3d(figure, position, list(zip(*geometry.joint_box())), title)
    for i, label in enumerate("xyz"):
        getattr(ax, f"set_{label}label")(_joint_label(geometry, i + 1), fontsize=8)
    ax.tick_params(labelsize=7)
    return ax


def _draw_solids(ax, solids, extent_scale, alpha=1.0, closed=True):
    """Draw (triangles, colour) pairs as one collection, so depth sorting spans all of them.

    ``closed``: each solid's triangles close a volume and are wound outwards
    (as :func:`_solid`'s).  An opaque closed solid hides those of its
    triangles that face away from the viewer (a line of sight meets a facing
    one first), so they are not drawn: about half of them, and mplot3d's
    cost is per triangle.
    """
    solids = [(t, c) for t, c in solids if len(t)]
    if not solids:
        return
    triangles = np.concatenate([t for t, _ in solids])
    colours = np.concatenate([_shade(t, c, extent_scale) for t, c in solids])
    colours[:, 3] = alpha
    if closed and alpha == 1.0:
        visible = _facing_viewer(ax, triangles)
        triangles, colours = triangles[visible], colours[visible]
    ax.add_collection3d(Poly3DCollection(triangles, facecolors=colours, edgecolors="none", linewidths=0,
                                           antialiased=False))


def _facing_viewer(ax, triangles):
    """Whether each triangle, of shape (t, 3, 3), is counter-clockwise as ``ax`` projects it; shape (t,)."""
    # The projection depends only on the view, the limits and the box aspect,
    # all set before anything is drawn, not on the figure's pixels.
    homogeneous = np.concatenate([triangles, np.ones(triangles.shape[:2] + (1,))], axis=2) @ ax.get_proj().T
    screen = homogeneous[..., :2] / homogeneous[..., 3:]
    edges = screen[:, 1:] - screen[:, :1]
    return edges[:, 0, 0] * edges[:, 1, 1] - edges[:, 0, 1] * edges[:, 1, 0] > 0


def _scale(grid):
    return np.array([a[-1] - a[0] for a in grid.axes])


def _legend(target, handles, **kwargs):
    target.legend(handles=handles, fontsize=8, framealpha=0.9, **kwargs)


def _section_legend(figure, handles):
    """A legend below a section, where it hides none of it."""
    columns = 2 if max(len(h.get_label()) for h in handles) <= 60 else 1
    rows = math.ceil(len(handles) / columns)
    figure.legend(handles=handles, fontsize=8, loc="lower center", ncols=columns, framealpha=0.9)
    figure.subplots_adjust(bottom=0.1 + 0.03 * rows, top=0.86)


def _swatch(colour, label):
    return Patch(facecolor=colour, edgecolor="0.3", linewidth=0.5, label=label)


def _section_axes(figure, position, phi, title):
    ax = figure.add_subplot(*position)
    ax.set_xlabel(f"x ({_LENGTH})")
    ax.set_ylabel(f"y ({_LENGTH})")
    ax.set_aspect("equal")
    ax.set_title(f"{title}, section at φ = {phi:.3f} rad", fontsize=10)
    return ax


def _draw_section(ax, grid, colours, image_labels, analysis):
    """An (x, y) label image: ``colours[k]`` for label k, the outside colour for -1."""
    table = np.vstack([np.array([to_rgba(c) for c in colours]).reshape(-1, 4), [_OUTSIDE_COLOUR]])
    x, y = grid.axes[0], grid.axes[1]
    image_labels = np.asarray(image_labels).reshape(len(x), len(y))
    rgba = table[np.where(image_labels >= 0, image_labels, len(table) - 1)]
    dx, dy = x[1] - x[0], y[1] - y[0]
    ax.imshow(np.transpose(rgba, (1, 0, 2)), origin="lower", interpolation="nearest",
              extent=(x[0] - dx / 2, x[-1] + dx / 2, y[0] - dy / 2, y[-1] + dy / 2))
    base = analysis.geometry.base
    ax.plot(base[:, 0], base[:, 1], "k^", markersize=6)
    for i, (bx, by) in enumerate(base):
        ax.annotate(f"A{i + 1}", (bx, by), textcoords="offset points", xytext=(5, 4), fontsize=8)


def _section_labels(grid, inside, labels):
    """Per-node image label for a section: the label where >= 0, else -2 (band) if in the workspace."""
    values = grid.volume(labels, inside)
    return np.where(values >= 0, values, np.where(inside.reshape(grid.shape), -2, -1))


def _band_table(colours, n_labels):
    """Colour table indexed by label, with label -2 (boundary band) at the end-1 slot."""
    return list(colours[:n_labels]) + [_BAND_COLOUR]


def _with_band(values, n_labels):
    return np.where(values == -2, n_labels, values)


def _cycle(colours, n):
    return [to_rgba(colours[i % len(colours)]) for i in range(n)]


# --------------------------------------------------------------------------
# The figures.  Each takes the analysis, the manipulator's display name and
# its validated parameters, and returns a matplotlib Figure.

def _workspace(analysis, name, *, phi=None):
    figure = _new_figure(FIGURES["workspace"].size)
    workspace = analysis.summary.workspace
    what = (f"workspace (volume {workspace.volume:.4g}, "
            f"{'dextrous: every orientation' if workspace.dextrous else 'not dextrous'})")
    _titles(figure, name, analysis, what)
    if phi is None:
        grid, inside = space_grid(analysis, GRID_3D)
        ax = _workspace_axes_3d(figure, (1, 1, 1), grid, "the workspace solid, cut open at φ = ±π")
        _draw_solids(ax, [(_solid(inside.reshape(grid.shape), grid.axes, 2), WORKSPACE_COLOUR)], _scale(grid))
        _legend(ax, [_swatch(WORKSPACE_COLOUR, "workspace (all joints within limits)")], loc="upper left")
        return figure
    grid, inside = _slice_grid(analysis, phi)
    ax = _section_axes(figure, (1, 1, 1), phi, "workspace")
    _draw_section(ax, grid, [WORKSPACE_COLOUR], np.where(inside, 0, -1).reshape(grid.shape), analysis)
    share = inside.mean()
    _section_legend(figure, [_swatch(WORKSPACE_COLOUR, f"workspace ({share:.1%} of the frame)"),
                             _swatch(_OUTSIDE_COLOUR, "outside")])
    return figure


def _singular_surface(analysis, name, *, phi=None):
    figure = _new_figure(FIGURES["singular-surface"].size)
    _titles(figure, name, analysis, "the singular surface det A = 0 (leg lines concurrent)")
    geometry = analysis.geometry
    if phi is None:
        grid, inside = space_grid(analysis, GRID_3D)
        ax = _workspace_axes_3d(figure, (1, 1, 1), grid, "singular surface inside the workspace")
        det = normalized_det_a(geometry, grid.points).reshape(grid.shape)
        surface = isosurface(det, grid.axes, 0.0)
        # Keep the part of the surface inside the workspace (triangle centroids).
        centroids = surface.mean(axis=1)
        keep = within_limits(geometry, inverse_kinematics(geometry, centroids))
        workspace = _solid(inside.reshape(grid.shape), grid.axes, 2)
        _draw_solids(ax, [(surface[keep], "#c0392b")], _scale(grid), closed=False)
        _draw_solids(ax, [(workspace, (0.6, 0.6, 0.6))], _scale(grid), alpha=0.07)
        _legend(ax, [_swatch("#c0392b", "det A = 0 in the workspace"),
                     _swatch((0.6, 0.6, 0.6, 0.3), "workspace (translucent)")], loc="upper left")
        return figure
    grid, inside = _slice_grid(analysis, phi)
    ax = _section_axes(figure, (1, 1, 1), phi, "singular curve over the aspects")
    n_aspects = len(analysis.aspect_signs)
    colours = [_lighten(c, 0.55) for c in _cycle(ASPECT_COLOURS, n_aspects)]
    values = _section_labels(grid, inside, analysis.labels.aspect)
    _draw_section(ax, grid, _band_table(colours, n_aspects), _with_band(values, n_aspects), analysis)
    det = normalized_det_a(geometry, grid.points).reshape(grid.shape)[:, :, 0]
    det = np.ma.masked_where(~inside.reshape(grid.shape)[:, :, 0], det)
    ax.contour(grid.axes[0], grid.axes[1], det.T, levels=[0.0], colors="k", linewidths=1.4)
    handles = [Line2D([], [], color="k", linewidth=1.4, label="det A = 0 (computed from the kinematics)")]
    handles += [_swatch(colours[a], f"aspect {a} (det A {'+' if s > 0 else '−'}), from the octree")
                for a, s in enumerate(analysis.aspect_signs.tolist())]
    handles.append(_swatch(_BAND_COLOUR, "boundary leaves"))
    _section_legend(figure, handles)
    return figure


def _lighten(colour, amount):
    rgba = np.array(to_rgba(colour))
    rgba[:3] = rgba[:3] + (1 - rgba[:3]) * amount
    return tuple(rgba)


def _aspects(analysis, name, *, phi=None):
    figure = _new_figure(FIGURES["aspects"].size)
    signs = analysis.aspect_signs.tolist()
    aspect_info = analysis.summary.aspects
    _titles(figure, name, analysis, f"{len(signs)} aspects (singularity-free regions)")
    colours = _cycle(ASPECT_COLOURS, len(signs))

    def label(a):
        volume = aspect_info[a].volume if a < len(aspect_info) else float("nan")
        return f"aspect {a}: det A {'> 0' if signs[a] > 0 else '< 0'}, volume {volume:.4g}"

    if phi is None:
        grid, inside = space_grid(analysis, GRID_3D)
        aspect = grid.volume(analysis.labels.aspect, inside)
        for a in range(len(signs)):
            ax = _workspace_axes_3d(figure, (1, len(signs), a + 1), grid, label(a))
            _draw_solids(ax, [(_solid(aspect == a, grid.axes, 2), colours[a])], _scale(grid))
        return figure
    grid, inside = _slice_grid(analysis, phi)
    ax = _section_axes(figure, (1, 1, 1), phi, "aspects")
    values = _section_labels(grid, inside, analysis.labels.aspect)
    _draw_section(ax, grid, _band_table(colours, len(signs)), _with_band(values, len(signs)), analysis)
    _section_legend(figure, [_swatch(colours[a], label(a)) for a in range(len(signs))]
                    + [_swatch(_BAND_COLOUR, "boundary leaves (on a surface: no region label)")])
    return figure


def _component_label(analysis, component, aspect):
    n = int(analysis.aspect_counts[component, aspect])
    total = int(analysis.joint_space.solutions[component])
    return f"component {component}: {total} FK solutions, {n} in this aspect"


def _region_solids(analysis, grid, inside, regions):
    """(triangles, colour) of each basic region, coloured by its basic component."""
    region = grid.volume(analysis.labels.basic_region, inside)
    component = analysis.regions.basic_component
    colours = _cycle(_COMPONENT_COLOURS, analysis.joint_space.n_components)
    return [(_solid(region == r, grid.axes, 2), colours[component[r]]) for r in regions]


def _basic_regions(analysis, name, *, aspect=0, phi=None):
    figure = _new_figure(FIGURES["basic-regions"].size)
    mine = np.nonzero(analysis.regions.aspect == aspect)[0]
    components = np.unique(analysis.regions.basic_component[mine])
    _titles(figure, name, analysis, f"the {len(mine)} basic regions of aspect {aspect}, coloured by association")
    colours = _cycle(_COMPONENT_COLOURS, analysis.joint_space.n_components)
    region_component = analysis.regions.basic_component
    handles = [_swatch(colours[c], f"{_component_label(analysis, c, aspect)}: "
                                   f"{int((region_component[mine] == c).sum())} region(s)")
               for c in components]
    if phi is None:
        grid, inside = space_grid(analysis, GRID_3D)
        ax = _workspace_axes_3d(figure, (1, 1, 1), grid,
                                "regions over one basic component share a colour")
        _draw_solids(ax, _region_solids(analysis, grid, inside, mine), _scale(grid))
        _legend(figure, handles, loc="lower center", ncols=1)
        return figure
    grid, inside = _slice_grid(analysis, phi)
    ax = _section_axes(figure, (1, 1, 1), phi, f"basic regions of aspect {aspect}")
    _draw_section(ax, grid, *_region_section(analysis, grid, inside, aspect, mine), analysis)
    handles += [_swatch(_OTHER_COLOUR, "other aspects"), _swatch(_BAND_COLOUR, "boundary leaves")]
    _section_legend(figure, handles)
    return figure


def _region_section(analysis, grid, inside, aspect, regions) -> tuple[list, np.ndarray]:
    """Colour table and image labels of an aspect's regions in a section (others grey)."""
    colours = _cycle(_COMPONENT_COLOURS, analysis.joint_space.n_components)
    component = analysis.regions.basic_component
    n_regions = len(analysis.regions.volume)
    region_colour = [_OTHER_COLOUR] * n_regions
    for r in regions:
        region_colour[r] = colours[component[r]]
    values = _section_labels(grid, inside, analysis.labels.basic_region)
    other_aspect = grid.volume(analysis.labels.aspect, inside)
    # Boundary leaves of other aspects read as "other aspect", not as a band of this one.
    values = np.where((values == -2) & (other_aspect >= 0) & (other_aspect != aspect), n_regions + 1, values)
    table = region_colour + [_BAND_COLOUR, _OTHER_COLOUR]
    return table, _with_band(values, n_regions)


def _uniqueness_domains(analysis, name, *, aspect=0, phi=None):
    figure = _new_figure(FIGURES["uniqueness-domains"].size)
    domains = [d.id for d in analysis.summary.uniqueness_domains if d.aspect == aspect]
    verification = [analysis.summary.uniqueness_domains[d].verification.passed for d in domains]
    _titles(figure, name, analysis, f"the {len(domains)} uniqueness domains of aspect {aspect} "
                                    f"({sum(verification)} pass their verification)")
    mine = np.nonzero(analysis.regions.aspect == aspect)[0]
    panels = [(f"domain {d}{'' if passed else ' (fails verification)'}\n"
               f"regions {', '.join(map(str, np.nonzero(analysis.membership[d])[0].tolist()))}",
               np.nonzero(analysis.membership[d])[0]) for d, passed in zip(domains, verification)]
    if not panels:
        # Still a picture of the aspect: what it holds instead of a domain.
        panels = [(f"aspect {aspect} holds no uniqueness domain: its {len(mine)} basic region(s)", mine)]
    columns = max(1, math.ceil(math.sqrt(len(panels) * 1.6)))
    rows = max(1, math.ceil(len(panels) / columns))
    small = len(panels) > 4
    if phi is None:
        # Many small panels: a coarser grid keeps the rendering time down.
        grid, inside = space_grid(analysis, GRID_3D if not small else 28)
        solids = dict(zip(mine.tolist(), _region_solids(analysis, grid, inside, mine)))
        if any(len(members) == 0 for _, members in panels):
            aspect_solid = (_solid(grid.volume(analysis.labels.aspect, inside) == aspect, grid.axes, 2),
                            _BAND_COLOUR)
    else:
        grid, inside = _slice_grid(analysis, phi)
    for k, (title, members) in enumerate(panels):
        if phi is None:
            ax = _workspace_axes_3d(figure, (rows, columns, k + 1), grid, title, small)
            # An aspect without labelled regions is drawn whole, in grey.
            _draw_solids(ax, [solids[r] for r in members.tolist()] or [aspect_solid], _scale(grid))
        else:
            ax = _section_axes(figure, (rows, columns, k + 1), phi, title)
            ax.set_title(title)
            if small:
                ax.set_xlabel("")
                ax.set_ylabel("")
                ax.tick_params(labelsize=6)
                # Every panel shows the same frame, so the outer ones carry its
                # ticks: inner tick labels ran into the titles below them, and
                # the ticks took two thirds of the figure's drawing time.
                if k + columns < len(panels):
                    ax.set_xticks([])
                if k % columns:
                    ax.set_yticks([])
            _draw_section(ax, grid, *_region_section(analysis, grid, inside, aspect, members), analysis)
        ax.title.set_fontsize(8)
    colours = _cycle(_COMPONENT_COLOURS, analysis.joint_space.n_components)
    components = np.unique(analysis.regions.basic_component[analysis.regions.aspect == aspect])
    handles = [_swatch(colours[c], _component_label(analysis, c, aspect)) for c in components]
    if phi is not None:
        handles.append(_swatch(_OTHER_COLOUR, f"not in the domain (section at φ = {phi:.3f} rad)"))
    if handles:
        _legend(figure, handles, loc="lower center", ncols=min(3, len(handles)))
    figure.subplots_adjust(left=0.02, right=0.98, bottom=0.1, top=0.88, wspace=0.08, hspace=0.25)
    return figure


def _joint_space(analysis, name):
    figure = _new_figure(FIGURES["joint-space"].size)
    js = analysis.joint_space
    counts = sorted(set(js.solutions.tolist()), reverse=True)
    _titles(figure, name, analysis, "the joint space by number of FK solutions (basic components)")
    geometry = analysis.geometry
    axes = [centred_axis(low, high, GRID_3D) for low, high in zip(*geometry.joint_box())]
    grid = locate_grid(js.tree, axes)
    component = grid.volume(js.component)
    colours = _cycle(_COMPONENT_COLOURS, js.n_components)
    for k, count in enumerate(counts):
        members = np.nonzero(js.solutions == count)[0]
        ax = _joint_axes_3d(figure, (1, len(counts), k + 1), geometry,
                            f"{count} solutions: {len(members)} region(s)")
        _draw_solids(ax, [(_solid(component == c, axes), colours[c]) for c in members], _scale(grid))
        _legend(ax, [_swatch(colours[c], f"component {c}") for c in members], loc="upper left")
    return figure


_SLICE_RESOLUTION = 201
_COUNT_COLOURS = {0: "#f2f2f2", 2: "#c6dbef", 4: "#6baed6", 6: "#08519c"}


def _joint_slice(analysis, name, *, leg=1, value=None):
    geometry = analysis.geometry
    if value is None:
        value = float(sum(bound[leg - 1] for bound in geometry.joint_box())) / 2
    section = joint_slice(geometry, leg, value, resolution=_SLICE_RESOLUTION)
    figure = _new_figure(FIGURES["joint-slice"].size)
    _titles(figure, name, analysis, f"the joint-space section at {geometry.joint_glyph}{leg} = {value:g}")
    a_name, b_name = (_joint_label(geometry, axis) for axis in section.axes)
    extent = (section.a[0], section.a[-1], section.b[0], section.b[-1])
    counts = sorted(set(np.unique(section.solutions).tolist()) | {0, 2, 4, 6})
    colour_of = np.array([to_rgba(_COUNT_COLOURS.get(c, "#fdae6b")) for c in range(max(counts) + 1)])
    fk = figure.add_subplot(1, 2, 1)
    fk.imshow(colour_of[section.solutions.T], origin="lower", extent=extent, interpolation="nearest", aspect="equal")
    for curve in section.singular_curves:
        fk.plot(curve[:, 0], curve[:, 1], color="k", linewidth=1.0)
    if len(section.cusps):
        fk.scatter(section.cusps[:, 0], section.cusps[:, 1], marker="*", s=140, color="#d62728", zorder=5,
                   edgecolor="k", linewidth=0.5)
    fk.set(xlabel=a_name, ylabel=b_name, xlim=extent[:2], ylim=extent[2:])
    fk.set_title(f"FK solutions, singular image and {len(section.cusps)} cusp(s) (direct computation)", fontsize=10)
    handles = [_swatch(_COUNT_COLOURS.get(c, "#fdae6b"), f"{c} solutions") for c in counts
               if (section.solutions == c).any()]
    handles += [Line2D([], [], color="k", linewidth=1.0, label="singular image (two solutions merge)"),
                Line2D([], [], marker="*", color="#d62728", linestyle="", markersize=11,
                       label="cusp (three solutions merge)")]
    _section_legend(figure, handles)
    # The analysis's own joint octree on the same section, for comparison.
    a, b = np.meshgrid(section.a, section.b, indexing="ij")
    points = np.empty(a.shape + (3,))
    points[..., leg - 1] = value
    points[..., section.axes[0] - 1], points[..., section.axes[1] - 1] = a, b
    js = analysis.joint_space
    component = js.component_of(points.reshape(-1, 3)).reshape(a.shape)
    colours = np.array([to_rgba(c) for c in _cycle(_COMPONENT_COLOURS, js.n_components)] + [_BAND_COLOUR])
    octree = figure.add_subplot(1, 2, 2)
    octree.imshow(colours[np.where(component >= 0, component, -1)].transpose(1, 0, 2), origin="lower",
                  extent=extent, interpolation="nearest", aspect="equal")
    for curve in section.singular_curves:
        octree.plot(curve[:, 0], curve[:, 1], color="k", linewidth=0.6, alpha=0.6)
    octree.set(xlabel=a_name, ylabel=b_name, xlim=extent[:2], ylim=extent[2:])
    octree.set_title("the analysis's basic components (grey: marked singular image)", fontsize=10)
    present = sorted(set(component[component >= 0].tolist()))
    _legend(octree, [_swatch(colours[c], f"component {c}: {js.solutions[c]} solutions") for c in present],
            loc="upper right")
    return figure


def _path(analysis, name, *, start=None, goal=None):
    figure = _new_figure(FIGURES["path"].size)
    if start is None:
        start, goal = default_path_poses(analysis)
    planned = plan(analysis, start, goal)
    direct = planned.direct_joint_motion
    verdict = "verified by FK continuation" if planned.verified else "NOT verified"
    _titles(figure, name, analysis, f"planned path (case {planned.case}, {verdict}) "
                                    "and the direct joint motion")
    start, goal = np.array(planned.start.pose), np.array(planned.goal.pose)
    path, joints = planned.workspace_path, planned.joint_path
    tracked, straight = direct.tracked_poses, direct.joint_path
    # Where the motion completes, or where it stops on the way.
    final = direct.final_pose if direct.final_pose is not None else direct.stop_pose
    lower, upper = workspace_extent(analysis)
    ws = _pose_axes_3d(figure, (1, 2, 1), [(lower[0], upper[0]), (lower[1], upper[1])], "workspace (x, y, φ)")
    geometry = analysis.geometry
    js = _joint_axes_3d(figure, (1, 2, 2), geometry,
                        f"joint space ({', '.join(geometry.joint_glyph + str(i) for i in (1, 2, 3))})")
    ws.plot(*_seam_broken(path).T, color="#1f77b4", linewidth=2.0, label="planned path (solid)")
    ws.plot(*_seam_broken(tracked).T, color="#d62728", linewidth=1.6, linestyle=":",
            label="direct joint motion (dotted)")
    js.plot(*joints.T, color="#1f77b4", linewidth=2.0)
    js.plot(*straight.T, color="#d62728", linewidth=1.6, linestyle=":")
    start_j, goal_j = inverse_kinematics(geometry, np.stack([start, goal]))
    final_j = inverse_kinematics(geometry, final[None])[0]
    for point, joint, marker, colour, label in (
            (start, start_j, "o", "#2ca02c", "start"), (goal, goal_j, "*", "k", "goal"),
            (final, final_j, "x", "#d62728", "where the direct motion ends")):
        ws.scatter(*point, marker=marker, s=110, color=colour, depthshade=False, label=label, zorder=5)
        js.scatter(*joint, marker=marker, s=110, color=colour, depthshade=False, zorder=5)
    for kind, marker, colour, label in (("characteristic_surface", "D", "#ff7f0e", "characteristic surface crossed"),
                                        ("singularity", "P", "#9467bd", "singular surface crossed")):
        index = [event.index for event in planned.events if event.kind == kind]
        if index:
            ws.scatter(*path[index].T, marker=marker, s=40, color=colour, depthshade=False, label=label, zorder=6)
            js.scatter(*joints[index].T, marker=marker, s=40, color=colour, depthshade=False, zorder=6)
    ws.legend(fontsize=8, loc="upper left")
    outcome = {"arrives": "arrives at the goal",
               "other_assembly_mode": "ends in another assembly mode",
               "singularity": f"stops at the singular surface ({direct.stop_fraction:.0%} of the way)",
               "working_mode": f"leaves the working mode ({direct.stop_fraction:.0%} of the way)",
               "joint_limits": f"leaves the joint limits ({direct.stop_fraction:.0%} of the way)"}[direct.outcome]
    figure.text(0.5, 0.03, f"start {np.round(start, 3).tolist()}: aspect {planned.start.aspect}, domains "
                f"{planned.start.uniqueness_domains}\ngoal {np.round(goal, 3).tolist()}: aspect "
                f"{planned.goal.aspect}, domains {planned.goal.uniqueness_domains}\n"
                f"the direct joint motion {outcome}", ha="center", fontsize=8.5)
    return figure


_MODE_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf")


def _default_pose(analysis):
    """A pose deep inside the largest basic region: the centre of its coarsest leaf, shape (3,)."""
    region = int(np.argmax(analysis.regions.volume))
    leaves = np.nonzero(analysis.labels.basic_region == region)[0]
    return analysis.tree.centers()[leaves[np.argmin(analysis.tree.levels[leaves])]]


def _draw_joints(ax, geometry):
    """What the actuated joints move along: a 3-PRR's rails within the slider limits, a 3-RRR's crank circles."""
    lower, upper = geometry.joint_box()
    if geometry.joint_is_angle:
        turn = np.linspace(0, 1, 181)
        for i, (a, radius) in enumerate(zip(geometry.base, geometry.joint_elbows(np.zeros((1, 3)))[0] - geometry.base)):
            angles = lower[i] + turn * (upper[i] - lower[i])
            r = np.hypot(*radius)
            ax.plot(a[0] + r * np.cos(angles), a[1] + r * np.sin(angles), color="0.6", linewidth=0.8,
                    linestyle="--", zorder=1)
    elif not np.allclose(geometry.joint_elbows(lower[None]), geometry.joint_elbows(upper[None])):
        ends = np.stack([geometry.joint_elbows(lower[None])[0], geometry.joint_elbows(upper[None])[0]])
        for i in range(3):
            ax.plot(ends[:, i, 0], ends[:, i, 1], color="0.45", linewidth=3.0, alpha=0.5, solid_capstyle="butt",
                    zorder=1)


def _draw_manipulator(ax, geometry, pose, elbows, colour, *, labels=False, style="-", alpha=1.0):
    """The platform at ``pose`` (3,), its legs from the base points through the elbows ``elbows`` (3, 2)."""
    base = np.asarray(geometry.base)
    c, s = np.cos(pose[2]), np.sin(pose[2])
    points = pose[:2] + geometry.platform @ np.array([[c, s], [-s, c]])
    ax.fill(*points.T, facecolor=colour, alpha=0.25 * alpha, edgecolor=colour, linewidth=1.5, linestyle=style,
            zorder=3)
    for i in range(3):
        ax.plot(*np.stack([base[i], elbows[i]]).T, color="k", linewidth=2.2, alpha=alpha, zorder=2)
        ax.plot(*np.stack([elbows[i], points[i]]).T, color=colour, linewidth=1.6, linestyle=style, alpha=alpha,
                zorder=2)
    ax.scatter(*elbows.T, s=28, color="white", edgecolor="k", zorder=4)
    if labels:
        for i in range(3):
            for point, text in ((base[i], f"A{i + 1}"), (elbows[i], f"C{i + 1}"), (points[i], f"B{i + 1}")):
                if text[0] == "C" and np.allclose(point, base[i]):
                    continue  # the 3-RPR's elbow is its base point
                ax.annotate(text, point, textcoords="offset points", xytext=(5, 4), fontsize=8)


def _manipulator(analysis, name, *, pose=None):
    geometry = analysis.geometry
    pose = _default_pose(analysis) if pose is None else np.asarray(pose, dtype=float)
    joints = inverse_kinematics(geometry, pose[None])
    if not within_limits(geometry, joints)[0]:
        raise FigureParameterError("pose", "must be in the workspace of the geometry's working mode "
                                           f"{list(geometry.working_mode)} (inverse kinematics within the limits)")
    figure = _new_figure(FIGURES["manipulator"].size)
    q = ", ".join(f"{v:.3g}" for v in joints[0])
    _titles(figure, name, analysis, f"the manipulator at pose {np.round(pose, 3).tolist()}, "
                                    f"{geometry.joint_glyph} = ({q})")
    elbows = np.broadcast_to(geometry.joint_elbows(joints), (1, 3, 2))[0]
    fk = forward_kinematics(geometry, joints, every_working_mode=True)
    solutions, tags = fk.poses[0, :fk.count[0]], fk.working_mode[0, :fk.count[0]]
    # One colour per assembly mode (two of one working mode would look alike if coloured by mode), the
    # pose's own in the left panel's colour; the line style tells the geometry's working mode from another.
    gaps = np.abs(wrap_angle(solutions[:, 2] - pose[2])) + np.abs(solutions[:, :2] - pose[:2]).sum(axis=1)
    own = int(np.argmin(gaps)) if len(gaps) else -1
    colours = {own: _MODE_COLOURS[0]}
    colours.update({k: _MODE_COLOURS[(rank + 1) % len(_MODE_COLOURS)]
                    for rank, k in enumerate(k for k in range(len(solutions)) if k != own)})
    here, every = figure.add_subplot(1, 2, 1), figure.add_subplot(1, 2, 2)
    for ax in (here, every):
        _draw_joints(ax, geometry)
        ax.plot(*np.asarray(geometry.base).T, "k^", markersize=7, zorder=4)
        ax.set_aspect("equal")
        ax.set(xlabel=f"x ({_LENGTH})", ylabel=f"y ({_LENGTH})")
    _draw_manipulator(here, geometry, pose, elbows, _MODE_COLOURS[0], labels=True)
    here.set_title(f"in its working mode {list(geometry.working_mode)}: legs A_i, C_i, B_i", fontsize=10)
    handles = []
    for k, (solution, tag) in enumerate(zip(solutions, tags.tolist(), strict=True)):
        mine = tuple(tag) == tuple(geometry.working_mode)
        colour = colours[k]
        _draw_manipulator(every, geometry, solution, elbows, colour, style="-" if mine else "--",
                          alpha=1.0 if mine else 0.7)
        handles.append(Line2D([], [], color=colour, linestyle="-" if mine else "--",
                              label=f"φ = {solution[2]:.2f}, working mode {list(tag)}"
                                    + (" (the geometry's)" if mine else "") + (", this pose" if k == own else "")))
    every.set_title(f"its {len(solutions)} assembly mode(s) at the same joints (the same elbows)", fontsize=10)
    _section_legend(figure, handles)
    return figure


def _seam_broken(poses):
    """Poses with a NaN row wherever φ wraps, so a line is not drawn across the seam; shape (k, 3)."""
    if len(poses) < 2:
        return poses
    jump = np.abs(np.diff(poses[:, 2])) > np.pi
    out = np.insert(poses, np.nonzero(jump)[0] + 1, np.nan, axis=0)
    return out


def default_path_poses(analysis: Analysis):
    """A deterministic default start and goal for the path figure.

    A pose deep inside the largest basic region whose component has several
    FK solutions in its aspect, and its nearest same-aspect FK sibling in
    another uniqueness domain (a case-2 pair).  Failing that, a sibling in
    another aspect of the same connected component (case 1); failing that,
    poses deep in the two largest regions of two aspects of one component
    (case 1 without a common joint vector), and only then a sibling in
    another component (case 0: no path to draw, but the two poses).

    Returns
    -------
    start, goal : array, shape (3,)

    Raises
    ------
    FigureParameterError
        When no such pair exists: start and goal must then be given.
    """
    geometry = analysis.geometry
    regions = analysis.regions
    counts = analysis.aspect_counts[regions.basic_component, regions.aspect]
    by_volume = np.argsort(-regions.volume, kind="stable")
    region_label = analysis.labels.basic_region
    levels = analysis.tree.levels
    # A same-aspect sibling is in the pose's connected component; one of another aspect may not be.
    for same_aspect, connected in ((True, True), (False, True), (False, False)):
        if not connected:
            pair = _two_aspects(analysis)
            if pair is not None:
                return pair
        # A same-aspect sibling needs a component with several solutions in the aspect.
        candidates = [r for r in by_volume if counts[r] >= 2] if same_aspect else list(by_volume)
        for r in candidates[:4]:
            # The coarsest leaves of the region lie farthest from its surfaces.
            leaves = np.nonzero(region_label == r)[0]
            leaves = leaves[np.argsort(levels[leaves], kind="stable")[:8]]
            for pose in analysis.tree.centers()[leaves]:
                pair = _sibling(analysis, geometry, pose, same_aspect, connected)
                if pair is not None:
                    return pose, pair
    raise FigureParameterError("start", "this manipulator has no pose with a labelled FK sibling: "
                                        "give start and goal")


def _two_aspects(analysis):
    """Poses of the two largest aspects of one component, or None: each its coarsest leaf's centre, in its
    largest basic region where it has one."""
    labels, levels = analysis.labels, analysis.tree.levels
    inside = np.flatnonzero((labels.aspect >= 0) & (labels.component >= 0))
    for component in np.unique(labels.component[inside]):
        mine = inside[labels.component[inside] == component]
        aspects = np.unique(labels.aspect[mine])
        if len(aspects) < 2:
            continue
        volume = analysis.tree.volumes()[mine]
        # The two aspects of the component's largest volume, each at its coarsest leaf in its largest region.
        by_aspect = np.bincount(labels.aspect[mine], weights=volume)
        first, second = np.argsort(-by_aspect, kind="stable")[:2]
        poses = []
        for aspect in (first, second):
            leaves = mine[labels.aspect[mine] == aspect]
            labelled = leaves[labels.basic_region[leaves] >= 0]
            if len(labelled):  # else a thin aspect of band leaves only: its coarsest leaf
                regions = np.bincount(labels.basic_region[labelled], weights=analysis.tree.volumes()[labelled])
                leaves = labelled[labels.basic_region[labelled] == np.argmax(regions)]
            poses.append(analysis.tree.centers()[leaves[np.argmin(levels[leaves])]])
        return poses[0], poses[1]
    return None


def _sibling(analysis, geometry, pose, same_aspect, connected):
    fk = forward_kinematics(geometry, inverse_kinematics(geometry, pose[None]))
    solutions = fk.poses[0, :fk.count[0]]
    info = analysis.classify_arrays(np.vstack([pose[None], solutions]))
    me = 0
    if info["basic_region"][me] < 0 or info["on_boundary"][me]:
        return None
    offset = solutions - pose
    offset[:, 2] = wrap_angle(offset[:, 2])
    distance = np.linalg.norm(offset * [1.0, 1.0, geometry.characteristic_length], axis=1)
    same = info["aspect"][1:] == info["aspect"][me]
    shared = (info["domains"][1:] & info["domains"][me]).any(axis=1)
    ok = ((distance > 1e-6 * geometry.characteristic_length) & (info["basic_region"][1:] >= 0)
          & ~info["on_boundary"][1:] & (same == same_aspect) & ~shared)
    if connected:
        ok &= info["component"][1:] == info["component"][me]
    if not ok.any():
        return None
    return solutions[np.argmin(np.where(ok, distance, np.inf))]


# --------------------------------------------------------------------------
# The registry of figures and their parameters.

@dataclass(frozen=True)
class FigureSpec:
    """One figure: its name, what it shows, its parameters, its size and its drawing function."""

    name: str
    description: str
    parameters: Mapping[str, str]
    size: tuple[int, int]
    draw: Callable[..., Figure]


_PHI = "Orientation (rad) of an (x, y) section; omitted: the 3-D view."
_ASPECT = "Aspect id (default 0)."
_POSE = "Pose 'x,y,phi'; start and goal go together (default: a pose and its same-aspect FK sibling)."
_ONE_POSE = "Pose 'x,y,phi' in the workspace (default: a pose deep inside the largest basic region)."
_LEG = "The fixed leg, 1, 2 or 3 (default 1)."
_VALUE = "Its joint value (a length, a slider position, a crank angle), within that leg's limits (default: the " \
    "middle of them)."

FIGURES: dict[str, FigureSpec] = {spec.name: spec for spec in (
    FigureSpec("workspace", "The workspace (x, y, φ): every pose whose joints, in the geometry's working mode, are "
               "within their limits.",
               {"phi": _PHI}, (800, 700), _workspace),
    FigureSpec("singular-surface", "The singular surface det A = 0 inside the workspace.",
               {"phi": _PHI}, (800, 700), _singular_surface),
    FigureSpec("aspects", "Each aspect: the singularity-free connected regions of the workspace.",
               {"phi": _PHI}, (1200, 620), _aspects),
    FigureSpec("basic-regions", "The basic regions of one aspect, coloured by association (basic component).",
               {"aspect": _ASPECT, "phi": _PHI}, (900, 820), _basic_regions),
    FigureSpec("uniqueness-domains", "The uniqueness domains of one aspect, one panel each, regions coloured "
               "by basic component.", {"aspect": _ASPECT, "phi": _PHI}, (1400, 1000), _uniqueness_domains),
    FigureSpec("joint-space", "The joint space (q1, q2, q3: ρ, s or θ): its basic components, by number of FK "
               "solutions.",
               {}, (1400, 520), _joint_space),
    FigureSpec("joint-slice", "A section of the joint space at one joint value: FK-solution counts, the singular "
               "image and its cusps, beside the analysis's basic components.", {"leg": _LEG, "value": _VALUE},
               (1300, 700), _joint_slice),
    FigureSpec("path", "A planned path (solid) beside the direct joint motion (dotted), with the surfaces "
               "it crosses.", {"start": _POSE, "goal": _POSE}, (1300, 640), _path),
    FigureSpec("manipulator", "The manipulator at a pose, its legs drawn through their elbows C_i, beside every "
               "assembly mode of its joint vector, each with its working mode.", {"pose": _ONE_POSE},
               (1300, 680), _manipulator),
)}
"""Every figure, by name.  One more figure is one more ``FigureSpec`` here."""


def _number(param: str, value: Any) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise FigureParameterError(param, "must be a number") from None
    if not math.isfinite(number):
        raise FigureParameterError(param, "must be finite")
    return number


def _pose_value(param, value):
    parts = value.split(",") if isinstance(value, str) else value
    try:
        parts = list(parts)
    except TypeError:
        raise FigureParameterError(param, "must be a pose x,y,phi") from None
    if len(parts) != 3:
        raise FigureParameterError(param, "must be a pose x,y,phi (three numbers)")
    pose = np.array([_number(param, v) for v in parts])
    if np.abs(pose).max() > 1e6:
        raise FigureParameterError(param, "coordinates must be at most 1e6 in magnitude")
    pose[2] = wrap_angle(pose[2])
    return tuple(pose.tolist())


def parse_params(name: str, analysis: Analysis, params: Mapping[str, object]) -> dict:
    """Validate the parameters of a figure; the canonical values, by name.

    Raises
    ------
    KeyError
        Unknown figure name.
    FigureParameterError
        A parameter the figure does not take, or a bad value.
    """
    spec = FIGURES[name]
    given = {k: v for k, v in params.items() if v is not None}
    for param in given:
        if param not in spec.parameters:
            raise FigureParameterError(param, f"figure {name} takes no {param} "
                                              f"(it takes: {', '.join(spec.parameters) or 'nothing'})")
    out: dict[str, Any] = {}
    if "phi" in given:
        # Rounded, so that phi and phi + 2 pi name the same (cached) figure.
        out["phi"] = round(float(wrap_angle(_number("phi", given["phi"]))), 12)
    if "aspect" in spec.parameters:
        value = given.get("aspect", 0)
        number = _number("aspect", value)
        if isinstance(value, bool) or not number.is_integer():
            raise FigureParameterError("aspect", "must be an integer")
        aspect = int(number)
        n_aspects = len(analysis.aspect_signs)
        if not 0 <= aspect < n_aspects:
            raise FigureParameterError("aspect", f"no aspect {aspect} (this analysis has {n_aspects})")
        out["aspect"] = aspect
    if "leg" in spec.parameters:
        leg = given.get("leg", 1)
        if isinstance(leg, bool) or str(leg) not in ("1", "2", "3"):
            raise FigureParameterError("leg", "must be 1, 2 or 3")
        out["leg"] = int(str(leg))
        if "value" in given:
            value = _number("value", given["value"])
            geometry = analysis.geometry
            low, high = (bound[out["leg"] - 1] for bound in geometry.joint_box())
            if not (geometry.joint_periodic[out["leg"] - 1] or low <= value <= high):
                raise FigureParameterError("value", f"must be within the limits of leg {out['leg']}: "
                                                    f"[{low:g}, {high:g}]")
            out["value"] = value
    for param in ("start", "goal", "pose"):
        if param in given:
            out[param] = _pose_value(param, given[param])
    if ("start" in given) != ("goal" in given):
        missing = "goal" if "start" in given else "start"
        raise FigureParameterError(missing, "start and goal go together")
    return out


def render(analysis: Analysis, name: str, title: str, **params) -> bytes:
    """The PNG of one figure.

    Parameters
    ----------
    analysis : Analysis
    name : str
        A key of :data:`FIGURES`.
    title : str
        The manipulator's name, shown in the title.
    **params
        The figure's parameters (see :data:`FIGURES`), validated here.

    Returns
    -------
    bytes
        A PNG image of the spec's size.
    """
    canonical = parse_params(name, analysis, params)
    for param in ("start", "goal", "pose"):
        if param in canonical:
            canonical[param] = np.array(canonical[param])
    return to_png(FIGURES[name].draw(analysis, title, **canonical))


def figure_files(analysis: Analysis, phi: float = 0.0) -> list[tuple[str, str, dict]]:
    """Every figure of an analysis as ``(file name, figure name, parameters)``.

    One file per aspect for the figures that take ``aspect``, and beside
    each space figure its (x, y) section at ``phi``.
    """
    files = []
    suffix = f"-phi{phi:.2f}".replace(".", "_")
    for name, spec in FIGURES.items():
        variants: list[tuple[str, dict[str, float]]] = [("", {})]
        if "aspect" in spec.parameters:
            variants = [(f"-aspect{a}", {"aspect": a}) for a in range(len(analysis.aspect_signs))]
        for label, params in variants:
            files.append((f"{name}{label}.png", name, params))
            if "phi" in spec.parameters:
                files.append((f"{name}{label}{suffix}.png", name, {**params, "phi": phi}))
    return files
