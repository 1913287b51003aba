"""Preview pictures of particle frames: a vectorised numpy splatting renderer (z-buffered shaded discs
over a checkered floor with soft contact shadows), composed with a colour bar by matplotlib."""
from __future__ import annotations

import io

import numpy as np

from ..io.atomic import atomic_write
from ..io.finite import require_finite
from .camera import Camera

_LIGHT = np.array([-0.35, 0.85, 0.55]) / np.linalg.norm([-0.35, 0.85, 0.55])
_BACKGROUND_TOP, _BACKGROUND_BOTTOM = np.array([0.20, 0.22, 0.26]), np.array([0.07, 0.07, 0.09])
_FLOOR_LIGHT, _FLOOR_DARK = np.array([0.46, 0.46, 0.48]), np.array([0.36, 0.36, 0.38])
_EDGE_COLOR, _EDGE_ALPHA = np.array([0.85, 0.87, 0.9]), 0.35
_MAX_SPLAT_RADIUS_PX = 10
_FLOOR_CHECKERS = 10  # checkers across the longer horizontal side of the domain


def _auto_particle_radius(positions: np.ndarray, lo, hi) -> float:
    """0.7 x the mean particle spacing (judged from the volume the particles occupy): neighbouring discs
    overlap, so surfaces read as closed rather than as a lattice."""
    if len(positions) == 0:
        return 0.0
    extent = np.maximum(np.ptp(positions, axis=0), 1e-3 * np.max(np.asarray(hi) - np.asarray(lo)))
    return 0.7 * float(np.prod(extent) / len(positions)) ** (1 / 3)


def _background(width: int, height: int) -> np.ndarray:
    blend = np.linspace(0, 1, height)[:, None, None]
    return np.broadcast_to((1 - blend) * _BACKGROUND_TOP + blend * _BACKGROUND_BOTTOM, (height, width, 3)).copy()


def _floor(camera: Camera, lo, hi, width, height, positions) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Floor colour, coverage (0..1, fading out at its rim) and depth per pixel."""
    rays = camera.rays(width, height)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (lo[1] - camera.eye[1]) / rays[..., 1]
    hit = camera.eye + np.where(t[..., None] > 0, t[..., None], np.nan) * rays
    span = np.array([hi[0] - lo[0], hi[2] - lo[2]])
    # Outside the domain footprint the floor fades to the background over 20 % of the domain size.
    rim = np.array([lo[0], lo[2]]), np.array([hi[0], hi[2]])
    xz = hit[..., [0, 2]]
    outside = np.maximum(np.maximum(rim[0] - xz, xz - rim[1]), 0) / (0.2 * span.max())
    with np.errstate(invalid="ignore"):
        coverage = np.nan_to_num(np.clip(1 - np.linalg.norm(outside, axis=-1), 0, 1))
        checker_size = span.max() / _FLOOR_CHECKERS
        parity = (np.floor((xz[..., 0] - lo[0]) / checker_size) + np.floor((xz[..., 1] - lo[2]) / checker_size)) % 2
    colour = np.where(parity[..., None] == 0, _FLOOR_LIGHT, _FLOOR_DARK)
    colour *= _contact_shadow(camera, lo, positions, width, height, span.max())[..., None]
    depth = np.where(coverage > 0, t, np.inf)  # rays have unit depth, so t is the depth
    return colour, coverage, depth


def _contact_shadow(camera, lo, positions, width, height, size) -> np.ndarray:
    """Brightness factor from particles dropped vertically onto the floor, blurred: a soft shadow that
    grows fainter with height above the floor."""
    if len(positions) == 0:
        return np.ones((height, width))
    dropped = positions.copy()
    dropped[:, 1] = lo[1]
    u, v, _ = camera.project(dropped)
    inside = (u >= 0) & (u < width) & (v >= 0) & (v < height)
    closeness = np.exp(-(positions[inside, 1] - lo[1]) / (0.25 * size))
    pixel = v[inside].astype(np.int64) * width + u[inside].astype(np.int64)
    density = np.bincount(pixel, weights=closeness, minlength=width * height).reshape(height, width)
    blur = max(2, int(0.012 * max(width, height)))
    for axis in (0, 1, 0, 1):  # two separable box blurs approximate a Gaussian
        density = _box_blur(density, blur, axis)
    typical = np.percentile(density[density > 0], 90) if np.any(density > 0) else 1.0
    return 1 - 0.55 * np.clip(density / typical, 0, 1)


def _box_blur(image: np.ndarray, radius: int, axis: int) -> np.ndarray:
    rows = np.moveaxis(image, axis, 0)
    running = np.cumsum(np.pad(rows, [(radius + 1, radius)] + [(0, 0)] * (rows.ndim - 1)), axis=0)
    blurred = (running[2 * radius + 1:] - running[:-(2 * radius + 1)]) / (2 * radius + 1)
    return np.moveaxis(blurred, 0, axis)


def _splat(camera: Camera, positions, radius_world, width, height):
    """Z-buffered discs: the index of the nearest particle per pixel (-1 for none), and the pixel's
    offset from that particle's centre in units of its on-screen radius (for sphere normals).
    ``radius_world``: one radius, or one per point."""
    u, v, depth = camera.project(positions)
    radius_world = np.broadcast_to(np.asarray(radius_world, dtype=float), (len(positions),))
    radius_px = np.clip(camera.focal * radius_world / np.maximum(depth, 1e-12), 0.5, _MAX_SPLAT_RADIUS_PX)
    visible = np.flatnonzero((depth > 0) & (u > -radius_px) & (u < width + radius_px)
                             & (v > -radius_px) & (v < height + radius_px))
    # One int64 key per fragment, depth in the high bits and particle index in the low bits, so one
    # np.minimum.at resolves visibility and remembers who won.
    index_bits = max(1, int(len(positions)).bit_length())
    depth_levels = (1 << (62 - index_bits)) - 1
    near, far = (depth[visible].min(), depth[visible].max() + radius_world.max()) if len(visible) else (0.0, 1.0)
    zbuffer = np.full(width * height, np.iinfo(np.int64).max, dtype=np.int64)
    reach = np.ceil(radius_px[visible]).astype(int)
    for extent in np.unique(reach):
        group = visible[reach == extent]
        gu, gv, g_radius, g_depth, g_world = u[group], v[group], radius_px[group], depth[group], radius_world[group]
        cu, cv = np.floor(gu).astype(np.int64), np.floor(gv).astype(np.int64)
        for oy in range(-extent, extent + 1):
            for ox in range(-extent, extent + 1):
                px, py = cu + ox, cv + oy
                q = ((px + 0.5 - gu) ** 2 + (py + 0.5 - gv) ** 2) / g_radius ** 2
                # The centre pixel is always drawn, so sub-pixel particles do not vanish.
                keep = (px >= 0) & (px < width) & (py >= 0) & (py < height)
                if ox or oy:
                    keep &= q <= 1
                q = q[keep]
                surface = g_depth[keep] - g_world[keep] * np.sqrt(np.clip(1 - q, 0, 1))
                level = ((surface - near) * (depth_levels / (far - near + 1e-30))).astype(np.int64)
                np.minimum.at(zbuffer, py[keep] * width + px[keep], (level << index_bits) | group[keep])
    covered = zbuffer != np.iinfo(np.int64).max
    winner = np.where(covered, zbuffer & ((1 << index_bits) - 1), -1)
    pixel_u = np.arange(width * height) % width + 0.5
    pixel_v = np.arange(width * height) // width + 0.5
    w = np.maximum(winner, 0)
    offset = np.stack([(pixel_u - u[w]) / radius_px[w], (pixel_v - v[w]) / radius_px[w]], axis=-1)
    surface_depth = np.where(covered, depth[w] - radius_world[w], np.inf)
    return winner.reshape(height, width), offset.reshape(height, width, 2), surface_depth.reshape(height, width)


def _sphere_normals(camera: Camera, offset: np.ndarray) -> np.ndarray:
    """The normal of the sphere each disc stands for, at each pixel's offset from the disc's centre."""
    nx, ny = offset[..., 0], -offset[..., 1]
    nz = np.sqrt(np.clip(1 - nx * nx - ny * ny, 0, 1))
    return nx[..., None] * camera.right + ny[..., None] * camera.up - nz[..., None] * camera.forward


def _shade(camera: Camera, base: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Blinn-Phong with one light and unit normals."""
    diffuse = np.clip(normal @ _LIGHT, 0, 1)
    halfway = _LIGHT - camera.forward
    specular = np.clip(normal @ (halfway / np.linalg.norm(halfway)), 0, 1) ** 40
    return np.clip(base * (0.28 + 0.72 * diffuse[..., None]) + 0.35 * specular[..., None], 0, 1)


def _edges(camera: Camera, lo, hi, width, height):
    """Depth per pixel of the domain box's edges (inf where none), drawn as 1-pixel lines."""
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    pairs = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
    samples = 4 * (width + height)
    t = np.linspace(0, 1, samples)[:, None]
    points = np.concatenate([corners[a] + t * (corners[b] - corners[a]) for a, b in pairs])
    u, v, depth = camera.project(points)
    inside = (u >= 0) & (u < width) & (v >= 0) & (v < height) & (depth > 0)
    buffer = np.full(width * height, np.inf)
    np.minimum.at(buffer, v[inside].astype(np.int64) * width + u[inside].astype(np.int64), depth[inside])
    return buffer.reshape(height, width)


_SOLID_COLOR = np.array([0.62, 0.63, 0.66])


def _visible_solid_points(camera: Camera, solids) -> np.ndarray:
    """Surface points of the colliders; a hollow one (a container) is cut away on the camera's side of
    its centre, so the liquid inside stays in view."""
    kept = [np.zeros((0, 3))]
    for points, cut_centre in solids or ():
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        if cut_centre is not None:
            points = points[(points - np.asarray(cut_centre, dtype=float)) @ camera.forward > 0]
        kept.append(points)
    return np.concatenate(kept)


def _surface_points(surface, positions, values):
    """Vertices of a reconstructed surface as splats: their radius (0.8 x the mean edge, so neighbours
    overlap and the surface reads closed), area-weighted vertex normals, and the value of the nearest
    particle (so categorical fields stay categories)."""
    import trimesh
    from scipy.spatial import cKDTree

    vertices, triangles = surface
    mesh = trimesh.Trimesh(np.asarray(vertices, float), np.asarray(triangles), process=False)
    if len(mesh.faces) == 0:
        return np.zeros((0, 3)), 0.0, np.zeros((0, 3)), np.zeros(0)
    radius = 0.8 * float(mesh.edges_unique_length.mean())
    nearest = cKDTree(positions).query(mesh.vertices)[1] if len(positions) else np.zeros(len(mesh.vertices), int)
    vertex_values = values[nearest] if len(values) else np.zeros(len(mesh.vertices))
    return np.asarray(mesh.vertices), radius, np.asarray(mesh.vertex_normals), vertex_values


def render_image(positions, values, domain_lo, domain_hi, colormap="viridis", vmin=None, vmax=None,
                 size=(800, 600), particle_radius=None, solids=None, surface=None) -> np.ndarray:
    """The shaded picture as an (height, width, 3) float array in [0, 1], without colour bar.

    ``solids``: (points, cut_centre) per collider, surface points drawn in grey; cut_centre (or None)
    removes the points nearer the camera than it (a cut-away of containers). ``surface``: (vertices,
    triangles) of the liquid's reconstructed surface, drawn lit with its own normals instead of the
    particles, coloured by the nearest particle's value."""
    import matplotlib

    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    values = np.asarray(values, dtype=float).reshape(-1)
    if len(values) != len(positions):
        raise ValueError(f"{len(values)} values for {len(positions)} particles")
    require_finite("position", positions, where="cannot render")
    require_finite("value", values, where="cannot render")
    lo, hi = np.asarray(domain_lo, float), np.asarray(domain_hi, float)
    width, height = size
    camera = Camera.framing(lo, hi, width, height)
    radius = particle_radius if particle_radius is not None else _auto_particle_radius(positions, lo, hi)

    image = _background(width, height)
    shadow_casters = positions if surface is None or len(positions) else np.asarray(surface[0], float)
    floor_colour, coverage, floor_depth = _floor(camera, lo, hi, width, height, shadow_casters)
    image = image * (1 - coverage[..., None]) + floor_colour * coverage[..., None]

    particle_depth = np.full((height, width), np.inf)
    solid_points = _visible_solid_points(camera, solids)
    low, high = _value_range(values, vmin, vmax) if len(values) else (0.0, 1.0)
    if surface is not None and len(surface[1]) == 0:  # nothing reconstructed (too few particles): splats
        surface = None
    if surface is not None:
        points, point_radius, normals, point_values = _surface_points(surface, positions, values)
    else:
        points, point_radius, normals, point_values = positions, radius, None, values
    if len(points) or len(solid_points):
        everything = np.concatenate([points, solid_points])
        radii = np.concatenate([np.full(len(points), point_radius), np.full(len(solid_points), radius)])
        winner, offset, particle_depth = _splat(camera, everything, radii, width, height)
        colours = matplotlib.colormaps[colormap](np.clip((point_values - low) / (high - low), 0, 1))[:, :3]
        colours = np.concatenate([colours.reshape(-1, 3), np.broadcast_to(_SOLID_COLOR, solid_points.shape)])
        normal = _sphere_normals(camera, offset)
        if normals is not None:  # surface vertices carry their own normals; solids stay spheres
            on_surface = (winner >= 0) & (winner < len(points))
            normal[on_surface] = normals[winner[on_surface]]
        shaded = _shade(camera, colours[np.maximum(winner, 0)], normal)
        front = (winner >= 0) & (particle_depth < floor_depth)
        image[front] = shaded[front]
    edge_depth = _edges(camera, lo, hi, width, height)
    on_top = edge_depth < particle_depth
    image[on_top] = (1 - _EDGE_ALPHA) * image[on_top] + _EDGE_ALPHA * _EDGE_COLOR
    return image


def _value_range(values, vmin, vmax) -> tuple[float, float]:
    low = float(values.min()) if vmin is None else float(vmin)
    high = float(values.max()) if vmax is None else float(vmax)
    if high <= low:  # a constant field still needs a usable scale
        low, high = low - 0.5, low + 0.5
    return low, high


def render_particles(path_png, positions, values, domain_lo, domain_hi, colormap="viridis", vmin=None,
                     vmax=None, size=(800, 600), title=None, label=None, particle_radius=None, solids=None,
                     surface=None, categories=None) -> None:
    """Render particles coloured by ``values`` to a PNG of exactly ``size`` = (width, height) pixels,
    with a colour bar (captioned ``label``) and an optional ``title``; written atomically.

    ``particle_radius`` [m] defaults to 0.7 x the mean particle spacing; ``solids`` and ``surface`` as in
    render_image. ``categories`` ({value: name}) marks ``values`` as labels (material, phase): a legend
    with one swatch per category replaces the colour bar."""
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    width, height = size
    image = render_image(positions, values, domain_lo, domain_hi, colormap, vmin, vmax, size, particle_radius,
                         solids, surface)
    values = np.asarray(values, dtype=float).reshape(-1)
    low, high = _value_range(values, vmin, vmax) if len(values) else (0.0, 1.0)

    dpi = 100
    figure = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
    axes = figure.add_axes((0, 0, 1, 1))
    axes.imshow(image, interpolation="nearest", aspect="auto")
    axes.set_axis_off()
    if categories:
        _legend(figure, axes, categories, colormap, low, high, label)
    else:
        bar_axes = figure.add_axes((1 - 60 / width, 0.25, 14 / width, 0.5))
        bar = figure.colorbar(ScalarMappable(norm=Normalize(low, high), cmap=colormap), cax=bar_axes)
        bar.outline.set_edgecolor((1, 1, 1, 0.4))
        bar_axes.tick_params(colors="white", labelsize=8, length=3)
        bar_axes.yaxis.set_ticks_position("left")
        if label:
            bar.set_label(label, color="white", fontsize=9)
            bar_axes.yaxis.set_label_position("left")
    if title:
        figure.text(12 / width, 1 - 12 / height, title, color="white", fontsize=11, va="top", ha="left")
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=dpi)
    atomic_write(path_png, buffer.getvalue())



def _legend(figure, axes, categories, colormap, low, high, label) -> None:
    """One swatch per category, in the colour render_image gives that value."""
    import matplotlib
    from matplotlib.patches import Patch

    cmap = matplotlib.colormaps[colormap]
    handles = [Patch(facecolor=cmap(float(np.clip((value - low) / (high - low), 0, 1))), edgecolor="white",
                     label=str(name)) for value, name in sorted(categories.items())]
    legend = axes.legend(handles=handles, loc="upper right", title=label, fontsize=9, title_fontsize=9,
                         frameon=True, facecolor=(0, 0, 0, 0.4), edgecolor=(1, 1, 1, 0.4), labelcolor="white")
    legend.get_title().set_color("white")
