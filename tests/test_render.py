"""Previews: pictures show particles where they are, in the colours their values ask for; MP4s encode."""
import matplotlib
import numpy as np
import pytest
from PIL import Image

from rheompm.errors import InputError, SimulationError
from rheompm.render import render_image, render_particles, write_mp4

LO, HI = [0.0, 0.0, 0.0], [1.0, 1.0, 1.0]


def cluster(center, half_width=0.06, n=2000, seed=0):
    return np.random.default_rng(seed).uniform(-half_width, half_width, (n, 3)) + center


def changed_pixels(positions, values, **kwargs):
    """Mask of pixels showing particles: changed from the picture of the empty domain, and coloured
    (background, floor, contact shadows and box edges are all grey)."""
    empty = render_image(np.zeros((0, 3)), np.zeros(0), LO, HI, **kwargs)
    image = render_image(positions, values, LO, HI, **kwargs)
    changed = np.any(np.abs(image - empty) > 1e-6, axis=-1)
    return changed & (np.ptp(image, axis=-1) > 0.05)


def test_png_has_requested_size_and_is_not_blank(tmp_path):
    path = tmp_path / "frame.png"
    render_particles(path, cluster([0.5, 0.3, 0.5]), np.ones(2000), LO, HI, size=(320, 240), title="t = 0 s")
    with Image.open(path) as image:
        assert image.size == (320, 240)
        pixels = np.asarray(image.convert("RGB")).astype(int)
    assert pixels.std() > 10
    assert [p.name for p in tmp_path.iterdir()] == ["frame.png"]


def test_particles_appear_where_they_are():
    left = changed_pixels(cluster([0.15, 0.3, 0.5]), np.zeros(2000), size=(200, 150))
    right = changed_pixels(cluster([0.85, 0.3, 0.5]), np.zeros(2000), size=(200, 150))
    half = left.shape[1] // 2
    assert left[:, :half].sum() > 50 and left[:, :half].sum() > 5 * left[:, half:].sum()
    assert right[:, half:].sum() > 50 and right[:, half:].sum() > 5 * right[:, :half].sum()
    high = changed_pixels(cluster([0.5, 0.85, 0.5]), np.zeros(2000), size=(200, 150))
    low = changed_pixels(cluster([0.5, 0.15, 0.5]), np.zeros(2000), size=(200, 150))
    rows = np.arange(150)[:, None]
    assert (rows * high).sum() / high.sum() < (rows * low).sum() / low.sum()  # y up is up on screen


def test_nearer_particles_hide_farther_ones():
    far = cluster([0.5, 0.5, 0.2], n=3000)
    near = cluster([0.5, 0.5, 0.8], n=3000, seed=1)
    image = render_image(np.concatenate([near, far]), np.r_[np.ones(3000), np.zeros(3000)], LO, HI,
                         colormap="coolwarm", size=(200, 150))
    hidden_order = render_image(np.concatenate([far, near]), np.r_[np.zeros(3000), np.ones(3000)], LO, HI,
                                colormap="coolwarm", size=(200, 150))
    np.testing.assert_allclose(image, hidden_order)  # depth decides, not the order particles come in
    covered = changed_pixels(near, np.ones(3000), size=(200, 150))
    assert (image[covered][:, 0] > image[covered][:, 2]).mean() > 0.9  # the near (red) one is in front


def test_colour_follows_values():
    positions = np.concatenate([cluster([0.2, 0.3, 0.5]), cluster([0.8, 0.3, 0.5], seed=1)])
    values = np.r_[np.zeros(2000), np.ones(2000)]
    image = render_image(positions, values, LO, HI, colormap="viridis", size=(200, 150))
    cold = changed_pixels(positions[:2000], values[:2000], size=(200, 150))
    hot = changed_pixels(positions[2000:], values[2000:], size=(200, 150))
    low_colour, high_colour = (np.array(matplotlib.colormaps["viridis"](x)[:3]) for x in (0.0, 1.0))
    for mask, expected, other in ((cold, low_colour, high_colour), (hot, high_colour, low_colour)):
        mean = image[mask].mean(axis=0)
        chroma = mean / mean.sum()
        # Shading scales brightness, so compare hue (the normalised colour), not intensity.
        assert np.linalg.norm(chroma - expected / expected.sum()) < np.linalg.norm(chroma - other / other.sum())
    clipped = render_image(positions, values, LO, HI, vmin=2.0, vmax=3.0, size=(200, 150))
    all_lowest = render_image(positions, np.zeros(4000), LO, HI, vmin=0.0, vmax=1.0, size=(200, 150))
    np.testing.assert_allclose(clipped[hot], all_lowest[hot])  # values below vmin take the lowest colour


def test_nonfinite_input_is_refused(tmp_path):
    positions = cluster([0.5, 0.5, 0.5], n=10)
    positions[4, 1] = np.inf
    with pytest.raises(SimulationError, match="position.*particle 4"):
        render_particles(tmp_path / "f.png", positions, np.zeros(10), LO, HI)
    assert list(tmp_path.iterdir()) == []


def test_mp4_is_written(tmp_path):
    frames = []
    for i in range(4):
        frames.append(tmp_path / f"frame_{i:04d}.png")
        render_particles(frames[-1], cluster([0.3 + 0.1 * i, 0.3, 0.5], n=500), np.full(500, i), LO, HI,
                         size=(161, 121), vmin=0, vmax=3)  # odd sizes exercise the yuv420p padding
    movie = tmp_path / "preview.mp4"
    write_mp4(frames, movie, fps=10)
    data = movie.read_bytes()
    assert len(data) > 1000 and data[4:8] == b"ftyp"
    assert sorted(p.name for p in tmp_path.iterdir() if p.suffix == ".mp4") == ["preview.mp4"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_mp4_errors_are_clear(tmp_path):
    with pytest.raises(InputError, match="no preview frames"):
        write_mp4([], tmp_path / "x.mp4", fps=10)
    small, large = tmp_path / "a.png", tmp_path / "b.png"
    render_particles(small, cluster([0.5, 0.5, 0.5], n=50), np.zeros(50), LO, HI, size=(80, 60))
    render_particles(large, cluster([0.5, 0.5, 0.5], n=50), np.zeros(50), LO, HI, size=(100, 60))
    with pytest.raises(InputError, match="must match"):
        write_mp4([small, large], tmp_path / "x.mp4", fps=10)
    assert not (tmp_path / "x.mp4").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_a_reconstructed_surface_is_drawn_closed_and_lit_from_above():
    """A sphere's surface mesh: its silhouette has no holes (every pixel inside the projected disc is
    drawn), and its upper half, facing the light, is brighter than its lower half."""
    import trimesh

    from rheompm.render.camera import Camera

    centre, r = np.array([0.5, 0.5, 0.5]), 0.2
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=r)
    sphere.apply_translation(centre)
    particles = np.random.default_rng(0).uniform(-r / 4, r / 4, (500, 3)) + centre  # well inside
    size = (200, 150)
    image = render_image(particles, np.zeros(500), LO, HI, colormap="gray", vmin=-1, vmax=0, size=size,
                         surface=(sphere.vertices, sphere.faces))
    camera = Camera.framing(LO, HI, *size)
    u, v, depth = camera.project(centre[None])
    radius_px = camera.focal * r / depth[0]
    rows, cols = np.mgrid[0:size[1], 0:size[0]]
    inside = (cols + 0.5 - u[0]) ** 2 + (rows + 0.5 - v[0]) ** 2 < (0.8 * radius_px) ** 2
    white = np.all(image > 0.25, axis=-1) & (np.ptp(image, axis=-1) < 1e-6)  # the sphere is grey-white
    assert white[inside].all()
    brightness = image.mean(axis=-1)
    upper, lower = inside & (rows < v[0]), inside & (rows > v[0])
    assert brightness[upper].mean() > brightness[lower].mean() + 0.1
    splats = render_image(particles, np.zeros(500), LO, HI, colormap="gray", vmin=-1, vmax=0, size=size)
    drawn_splats = np.all(splats > 0.25, axis=-1) & (np.ptp(splats, axis=-1) < 1e-6)
    assert drawn_splats[inside].mean() < 0.7  # the surface, not the particles, was drawn


def test_categorical_fields_get_a_legend_not_a_colour_bar(tmp_path):
    positions = np.concatenate([cluster([0.3, 0.3, 0.5]), cluster([0.7, 0.3, 0.5], seed=1)])
    values = np.r_[np.zeros(2000), np.ones(2000)]
    size = (400, 300)
    bar, legend = tmp_path / "bar.png", tmp_path / "legend.png"
    render_particles(bar, positions, values, LO, HI, size=size, label="material")
    render_particles(legend, positions, values, LO, HI, size=size, label="material",
                     categories={0: "water", 1: "honey"})

    def pixels(path):
        with Image.open(path) as image:
            return np.asarray(image.convert("RGB")).astype(float) / 255

    def has_colour(region, rgb):
        return np.any(np.all(np.abs(region - np.asarray(rgb)) < 0.02, axis=-1))

    strip = (slice(int(0.3 * size[1]), int(0.7 * size[1])), slice(size[0] - 58, size[0] - 48))
    mid = matplotlib.colormaps["viridis"](0.5)[:3]  # only a colour bar shows the middle of the scale
    assert has_colour(pixels(bar)[strip], mid)
    assert not has_colour(pixels(legend)[strip], mid)
    corner = pixels(legend)[: size[1] // 3, size[0] // 2:]
    for value in (0.0, 1.0):
        assert has_colour(corner, matplotlib.colormaps["viridis"](value)[:3])
