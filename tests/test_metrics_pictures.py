"""Tests of the Metrics and Pictures sections. Every expectation is derived by hand
(geometry, or the statistics of uniform samples), never taken from the code's output."""
import time
import warnings
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
import trimesh

import sp_sdf

ROOT = Path(__file__).resolve().parents[1]

# Meshes are moved and scaled to arbitrary coordinates: the metrics must undo that.
SHIFT, SCALE = np.array([5.0, -2.0, 1.0]), 3.7


def placed(mesh):
    return trimesh.Trimesh(mesh.vertices * SCALE + SHIFT, mesh.faces, process=False)


def sphere(radius=1.0, center=(0, 0, 0), subdivisions=5):
    return trimesh.creation.icosphere(subdivisions, radius).apply_translation(center)


def unit_diagonal(radius):
    """The bounding-box diagonal of a sphere: its box is a cube of side 2r."""
    return 2 * radius * np.sqrt(3)


# ----------------------------------------------------------------------------
# Metrics


def sagitta(mesh, radius):
    """How far an inscribed polyhedral sphere falls inside the true one: radius minus
    the distance from the centre to its nearest face plane."""
    normal = mesh.face_normals
    return radius - np.abs((normal * mesh.triangles[:, 0]).sum(1)).min()


def test_a_mesh_against_itself_gives_zero():
    mesh = placed(trimesh.load(ROOT / "shapes" / "creature_gt.ply"))
    m = sp_sdf.mesh_metrics(mesh, mesh, samples=20_000)
    assert m["chamfer"] < 1e-6 and m["hausdorff"] < 1e-6
    assert m["iou"] == 1.0
    assert m["components"] == 1
    assert m["samples"] == 20_000


@pytest.mark.parametrize("n", [200, 20_000])
def test_concentric_spheres_give_their_gap_at_any_sample_count(n):
    # gt is the bigger sphere, so distances are in units of its diagonal 2 R sqrt 3.
    # Every point of one polyhedral sphere is within its sagitta of the true sphere,
    # so every distance is the gap up to the larger sagitta.
    r, R = 1.0, 1.2
    inner, outer = sphere(r), sphere(R)
    m = sp_sdf.mesh_metrics(placed(inner), placed(outer), samples=n)
    gap, tol = (R - r) / unit_diagonal(R), sagitta(outer, R) / unit_diagonal(R)
    assert tol < 0.01 * gap
    assert m["chamfer"] == pytest.approx(gap, abs=tol)
    assert m["hausdorff"] == pytest.approx(gap, abs=tol)
    # IoU = volume ratio, sampled: std sqrt(p (1 - p) / n_union), where n_union ~ 0.52 n
    # of the points fall in the bigger ball (its share of its box)
    p = inner.volume / outer.volume
    assert m["iou"] == pytest.approx(p, abs=4 * np.sqrt(p * (1 - p) / (0.52 * n)) + 1e-9)


def test_a_cube_against_the_same_cube_shifted():
    # A = [0,1]^3 and B = A + (d, 0, 0), gt diagonal sqrt 3. The farthest points are
    # A's face x = 0 (and B's x = 1 + d), at distance d. The mean distance from A's
    # surface (6 unit faces) to B's: face x = 0 at d; face x = 1 lies inside B, at
    # min(d, distance to its square's edge), whose mean is the integral of
    # P(edge distance > t) = (1 - 2t)^2 over [0, d]; the four side faces are on B's
    # sides but for the strip x < d, at d - x (mean d^2 / 2 each). B to A is the same.
    # IoU: the union of both boxes is exactly A or B, so IoU = (1 - d) / (1 + d).
    d, n = 0.1, 20_000
    a = trimesh.creation.box(bounds=[[0, 0, 0], [1, 1, 1]])
    b = trimesh.creation.box(bounds=[[d, 0, 0], [1 + d, 1, 1]])
    m = sp_sdf.mesh_metrics(placed(a), placed(b), samples=n)
    mean = (d + (1 - (1 - 2 * d) ** 3) / 6 + 4 * d ** 2 / 2) / 6 / np.sqrt(3)
    # sampling std of each directed mean: below the std of a distance in [0, d] / sqrt(n)
    assert m["chamfer"] == pytest.approx(mean, abs=4 * d / np.sqrt(3) / np.sqrt(2 * n))
    assert m["hausdorff"] == pytest.approx(d / np.sqrt(3), rel=1e-9)
    p = (1 - d) / (1 + d)
    assert m["iou"] == pytest.approx(p, abs=4 * np.sqrt(p * (1 - p) / n))
    assert abs(m["iou"] - 0.9) > 0.05  # the ground truth's box alone would give 1 - d


def test_a_far_away_piece_is_a_component_and_counts_in_the_iou():
    gt = sphere(1.0, subdivisions=4)
    blob = sphere(0.2, center=(3, 0, 0), subdivisions=3)
    pred = trimesh.util.concatenate([gt, blob])
    n = 50_000
    m = sp_sdf.mesh_metrics(placed(pred), placed(gt), samples=n)
    assert m["components"] == 2
    # the blob's far side, at x = 3.2, is 2.2 from the gt's nearest point (1, 0, 0)
    assert m["hausdorff"] == pytest.approx(2.2 / unit_diagonal(1.0), rel=0.01)
    # the points are drawn in the union of both boxes, 4.2 x 2 x 2: the blob's share
    # of that box is q, and IoU = gt / (gt + blob)
    q = blob.volume * SCALE ** 3 / (16.8 * SCALE ** 3)
    expected = gt.volume / (gt.volume + blob.volume)
    assert m["iou"] == pytest.approx(expected, abs=4 * np.sqrt(q / n) / 0.25)
    assert m["iou"] < 1


def holed_sphere():
    """A UV sphere of radius 1 without its faces above the ring at z0 ~ 0.92: the hole
    is bounded by that ring, a circle of radius sqrt(1 - z0^2) in the plane z = z0."""
    closed = trimesh.creation.uv_sphere(1.0, count=[32, 64])
    z = closed.vertices[:, 2]
    z0 = np.unique(z[z > 0.9]).min()
    keep = z[closed.faces].min(1) < z0 - 1e-9
    return closed, trimesh.Trimesh(closed.vertices, closed.faces[keep], process=False), z0


def winding_on_axis(h, z0):
    """Winding number of the holed unit sphere at (0, 0, h), h < z0: 1 inside the
    sphere (0 outside) minus the hole's share. The hole subtends the solid angle of
    its boundary disc, 2 pi (1 - cos), cos = (z0 - h) / distance to the rim."""
    rim = np.hypot(z0 - h, np.sqrt(1 - z0 ** 2))
    return (np.abs(h) < 1) - (1 - (z0 - h) / rim) / 2


def test_inside_a_sphere_with_a_hole():
    closed, holed, z0 = holed_sphere()
    assert closed.is_watertight and not holed.is_watertight
    h = np.array([-1.5, -0.9, -0.5, 0.0, 0.5, 1.2])
    points = np.stack([0 * h, 0 * h, h], 1)
    expected = winding_on_axis(h, z0)
    assert expected[3] == pytest.approx((1 + z0) / 2)  # at the centre: the cap's share
    assert np.all(np.abs(expected - 0.5) > 0.3)  # no point near the threshold
    assert list(sp_sdf.inside(holed, points)) == list(expected > 0.5)
    # away from the hole (z < 0), where its share is below (1 - z0) / 2 = 0.04
    rng = np.random.default_rng(0)
    direction = rng.normal(size=(2000, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    direction = direction[direction[:, 2] < 0]
    assert sp_sdf.inside(holed, direction * rng.uniform(0, 0.95, (len(direction), 1))).all()
    assert not sp_sdf.inside(holed, direction * rng.uniform(1.05, 3, (len(direction), 1))).any()


def test_iou_against_an_open_ground_truth():
    closed = sphere(subdivisions=4)
    removed = closed.triangles_center[:, 2] > 0.9  # 5 % of the faces
    holed = trimesh.Trimesh(closed.vertices, closed.faces[~removed], process=False)
    assert not holed.is_watertight
    # Inside, the holed mesh's w = 1 - w(removed faces), and that is > 0.5 below the
    # plane z = z0 under all removed faces, as they cannot fill half the view from
    # there. So only the cap above z0 can be lost: volume pi h^2 (3 - h) / 3, h = 1 - z0.
    z0 = closed.vertices[closed.faces[removed], 2].min()
    lost = np.pi * (1 - z0) ** 2 * (2 + z0) / 3 / (4 * np.pi / 3)
    iou = sp_sdf.mesh_metrics(placed(closed), placed(holed), samples=20_000)["iou"]
    assert 1 - lost - 0.003 < iou <= 1  # 0.003: 3 sampling std of the lost share


def test_components_counts_pieces_not_vertices():
    two = trimesh.util.concatenate([sphere(subdivisions=2),
                                    sphere(center=(3, 0, 0), subdivisions=2)])
    lone_vertex = trimesh.Trimesh(np.vstack([two.vertices, [9, 9, 9]]), two.faces, process=False)
    assert sp_sdf.components(sphere(subdivisions=2)) == 1
    assert sp_sdf.components(lone_vertex) == 2


def test_the_exact_sdf_on_the_grid_is_a_spheres_and_breaks_what_is_thinner_than_a_cell():
    """tests/quality.py's perfect field of a mesh in original coordinates: libigl's distance with the
    winding number's sign, in the cloud's normalised box, against |x - c| - r; and its pieces on a
    64^3 grid of the box (spacing 0.032): two balls are two pieces, and a slab 0.01 thick between
    grid planes has no grid point inside, so no piece."""
    import quality
    cloud = sp_sdf.PointCloud(np.zeros((1, 3), np.float32), None, np.array([5.0, -2.0, 1.0]), 0.5)
    original = lambda mesh: mesh.apply_scale(1 / cloud.scale).apply_translation(cloud.center)  # noqa: E731
    ball = original(sphere(center=(0.3, 0.1, 0.0), radius=0.4, subdivisions=5))
    x = np.random.default_rng(0).uniform(-1, 1, (2000, 3))
    exact = np.linalg.norm(x - (0.3, 0.1, 0.0), axis=1) - 0.4
    with sp_sdf.torch.no_grad():
        f = quality.ExactSDF(ball, cloud)(sp_sdf.torch.from_numpy(x)).numpy()
    assert np.abs(f - exact).max() < 2e-4  # the icosphere's flat faces sag by r (1 - cos) < 1e-4
    two = original(trimesh.util.concatenate([sphere(center=(-0.5, 0, 0), radius=0.3, subdivisions=3),
                                             sphere(center=(0.5, 0, 0), radius=0.3, subdivisions=3)]))
    assert quality.pieces_on_grid(two, cloud, 64) == 2
    z = -1 + 2 / 63 * 30.5  # halfway between two grid planes
    slab = original(trimesh.creation.box((1.0, 1.0, 0.01), trimesh.transformations.translation_matrix((0, 0, z))))
    with pytest.raises(sp_sdf.UserError, match="no zero crossing"):  # nothing of it is on the grid
        quality.pieces_on_grid(slab, cloud, 64)
    assert quality.pieces_on_grid(trimesh.util.concatenate([two, slab]), cloud, 64) == 2


def test_narrow_places_are_the_crevices_and_thin_parts_under_a_cell():
    """tests/quality.py's narrow places, against geometry with known widths (cell 0.02): a ball has
    none; a plate 0.01 thick is narrow all over but its rim (0.08 of its area 8.08); two unit cubes 0.005 apart are narrow on their facing faces, 2 of their 12. A speck in
    their gap counts as narrow, one as near a plain face does not, nor does the largest piece."""
    import quality
    ball, plate = sphere(radius=0.5, subdivisions=4), trimesh.creation.box((2.0, 2.0, 0.01))
    cubes = trimesh.util.concatenate([trimesh.creation.box((1, 1, 1)),
                                      trimesh.creation.box((1, 1, 1)).apply_translation((1.005, 0, 0))])
    assert quality.narrow_share(ball, 0.02, 0) == 0
    assert abs(quality.narrow_share(plate, 0.02, 0) - (1 - 0.08 / 8.08)) < 0.01
    assert abs(quality.narrow_share(cubes, 0.02, 0) - 2 / 12) < 0.01
    fit = trimesh.util.concatenate([trimesh.creation.box((2.005, 1, 1)).apply_translation((0.5025, 0, 0)),
                                    sphere(center=(0.5025, 0.2, 0.1), radius=0.002, subdivisions=1),
                                    sphere(center=(0.0, 0.0, 0.51), radius=0.002, subdivisions=1)])
    assert sp_sdf.components(fit) == 3
    assert quality.narrow_pieces(fit, cubes, 0.02) == 1


# ----------------------------------------------------------------------------
# Pictures


def read_png(path, width, height):
    """The picture, after checking that it is a PNG of about the given size, not blank."""
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    image = matplotlib.image.imread(path)
    assert 0.8 * width <= image.shape[1] <= 1.25 * width
    assert 0.8 * height <= image.shape[0] <= 1.25 * height
    assert image[..., :3].std() > 0.05  # a blank or single-colour picture has ~0
    return image


def fake_log(steps=300, as_strings=False):
    rows = []
    for step in range(steps):
        alpha = 0.02 * 0.01 ** (step / 100) if step < 100 else 0.0
        terms = dict(surface=100 * np.exp(-step / 30) + 0.1, normal=3 * np.exp(-step / 100) + 0.2,
                     eikonal=0.5 + 0.1 * np.sin(step), offsurface=np.exp(-step / 50) + 0.01)
        lr = 1e-3 * (0.01 + 0.99 * (1 + np.cos(np.pi * max(step - 180, 0) / 120)) / 2)
        row = dict(step=step, seconds=0.1 * step, alpha=alpha, lr=lr, lr_table=lr, total=sum(terms.values()),
                   **terms)
        rows.append({k: str(v) for k, v in row.items()} if as_strings else row)
    return rows


@pytest.mark.parametrize("as_strings", [False, True])  # as returned by train, as read from csv
def test_plot_losses(tmp_path, as_strings):
    """The surface term, drawn in matplotlib's first colour, falls from 100 to 0.1 over the
    first half: its curve must be high on the left of the plot and low in the middle. The MLP's
    learning rate, olive in the panel below, falls to 1 % over the last 40 %."""
    path = tmp_path / "losses.png"
    sp_sdf.plot_losses(fake_log(as_strings=as_strings), path)
    image = read_png(path, 700, 500)
    olive = np.abs(image[..., :3] - np.array([0xBC, 0xBD, 0x22]) / 255).max(2) < 0.1  # tab:olive
    rows, columns = np.nonzero(olive)
    width = image.shape[1]  # steps 0-300 span about 0.14-0.84 of it; the legend is at the lower left
    early, late = [rows[(columns > a * width) & (columns < b * width)] for a, b in ((0.32, 0.5), (0.74, 0.82))]
    assert len(early) and len(late) and np.median(early) > 0.7 * image.shape[0]  # in the lower panel
    assert np.median(early) < np.median(late) - 0.05 * image.shape[0]
    assert path.stat().st_size < 200_000
    blue = np.abs(image[..., :3] - np.array([0x1F, 0x77, 0xB4]) / 255).max(2) < 0.1  # colour C0
    rows, columns = np.nonzero(blue)
    width = image.shape[1]
    left = rows[(columns > 0.1 * width) & (columns < 0.2 * width)]
    middle = rows[(columns > 0.4 * width) & (columns < 0.55 * width)]  # the legend is at the right
    assert len(left) and len(middle) and np.median(left) < np.median(middle) - 0.2 * image.shape[0]


def test_plot_slice_puts_the_first_index_horizontal(tmp_path):
    u = np.linspace(-1, 1, 128)
    values = np.repeat(u[:, None], 128, axis=1)  # f = u, the horizontal coordinate
    path = tmp_path / "slice.png"
    sp_sdf.plot_slice(values, path, title="f = u")
    image = read_png(path, 520, 440)
    h, w = image.shape[:2]
    patch = lambda x: np.median(image[h // 2 - 5:h // 2 + 5, int(x * w):int(x * w) + 10, :3],
                                axis=(0, 1))
    left, right = patch(0.2), patch(0.65)  # inside the plot, which spans ~0.13-0.75 of w
    assert left[2] > left[0] + 0.2 and right[0] > right[2] + 0.2  # blue left, red right


def test_iso_levels_are_the_multiples_of_the_step_within_reach():
    assert np.allclose(sp_sdf.iso_levels(np.array([-0.12, 0.31])),
                       [-0.1, -0.05, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3])
    diverged = sp_sdf.iso_levels(np.array([-4e4, 7e4]))  # a field that ran away: 70 levels each side
    assert np.allclose(diverged, np.delete(np.arange(-70, 71), 70) * 0.05)


def test_plot_slice_draws_the_zero_set_of_a_circle_where_it_is(tmp_path):
    """The SDF of a circle of radius 0.5 centred at (0.2, -0.1): the black zero contour must
    lie at that circle, measured in the picture. The plot's square [-1, 1]^2 is found as the
    box of its strongly coloured pixels (the colour bar lies to its right, beyond 0.78 of the
    width)."""
    u = np.linspace(-1, 1, 200)
    values = np.hypot(u[:, None] - 0.2, u[None, :] + 0.1) - 0.5
    path = tmp_path / "slice.png"
    sp_sdf.plot_slice(values, path)
    image = read_png(path, 520, 440)[..., :3]
    width = image.shape[1]
    coloured = (image.max(2) - image.min(2) > 0.3) & (np.arange(width) < 0.78 * width)[None, :]
    rows, columns = np.nonzero(coloured)
    top, bottom, left, right = rows.min(), rows.max(), columns.min(), columns.max()
    assert (bottom - top) == pytest.approx(right - left, rel=0.03)  # a square
    black = image.max(2) < 0.2
    black[:top] = black[bottom + 1:] = black[:, :left] = black[:, right + 1:] = False
    rows, columns = np.nonzero(black)
    x = (columns - left) / (right - left) * 2 - 1
    y = 1 - (rows - top) / (bottom - top) * 2  # rows go down, y up
    radius = np.hypot(x - 0.2, y + 0.1)
    assert len(radius) > 100 and np.abs(radius - 0.5).max() < 0.03
    angle = np.arctan2(y + 0.1, x - 0.2)
    assert np.histogram(angle, bins=8, range=(-np.pi, np.pi))[0].min() > 5  # all the way round


@pytest.mark.parametrize("center", [(0, 0, 0), (3e6, -1e6, 2e6)])  # and far from the origin
def test_render_views_of_a_sphere_frame_and_light_it(center):
    image = sp_sdf.render_views(sphere(subdivisions=3, center=center), [(20, 30)], size=200)[0]
    covered = (image < 0.99).any(axis=2)
    # a sphere's outline is a disc, in the middle; the picture fits it to 92 % of the width
    assert covered.mean() == pytest.approx(np.pi * 0.46 ** 2, rel=0.02)
    rows, columns = np.nonzero(covered)
    assert abs(rows.mean() - 99.5) < 0.5 and abs(columns.mean() - 99.5) < 0.5
    row, column = np.mgrid[:200, :200] + 0.5 - 100
    assert covered[np.hypot(row, column) < 0.44 * 200].all()  # and leaves no hole in it
    # the light comes from the upper left
    brightness = np.where(covered, image.mean(axis=2), np.nan)
    assert np.nanmean(brightness[:100, :100]) > np.nanmean(brightness[100:, 100:]) + 0.1


@pytest.mark.slow
def test_render_preview_of_a_million_faces(tmp_path):
    mesh = sphere(subdivisions=8)  # 1.3M faces
    path = tmp_path / "preview.png"
    start = time.perf_counter()
    sp_sdf.render_preview(mesh, path, title=f"{len(mesh.faces)} faces")
    print(f"render_preview: {len(mesh.faces)} faces in {time.perf_counter() - start:.1f} s")
    read_png(path, 960, 350)


def test_plot_compare(tmp_path):
    a, b, c = sphere(subdivisions=4), sphere(subdivisions=2), sphere(subdivisions=1)
    path = tmp_path / "compare.png"
    logs = {"fine": fake_log(), "coarse": fake_log(200), "coarsest": fake_log(100)}
    sp_sdf.plot_compare({"fine": a, "coarse": b, "coarsest": c}, logs, path)
    read_png(path, 780, 560)


def test_plot_compare_of_screened_poisson_alone_has_no_loss_panel(tmp_path):
    """A run without a loss (log None: screened Poisson) gets a preview; alone, the picture is the
    previews' row only, drawn without a warning (an empty legend warns); beside a fit, the fit's curve."""
    path = tmp_path / "compare.png"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sp_sdf.plot_compare({"poisson": sphere(subdivisions=3)}, {"poisson": None}, path)
    read_png(path, 600, 300)
    sp_sdf.plot_compare({"poisson": sphere(subdivisions=3), "exp": sphere(subdivisions=2)},
                        {"poisson": None, "exp": fake_log()}, path)
    read_png(path, 600, 560)


def test_compare_table():
    results = {"no SP": dict(chamfer=0.00123456, hausdorff=0.0456789, iou=0.987654,
                             components=3, train_seconds=12.345),
               "SP": dict(chamfer=0.001, hausdorff=0.02, iou=1.0, components=1,
                          train_seconds=100.0)}
    lines = sp_sdf.compare_table(results).splitlines()
    assert len(lines) == 4
    header = [cell.strip() for cell in lines[0].strip("|").split("|")]
    assert header == ["method", "Chamfer", "Hausdorff", "IoU", "components", "train s"]
    assert [cell.strip() for cell in lines[2].strip("|").split("|")] == [
        "no SP", "0.001235", "0.04568", "0.9877", "3", "12.3"]
    assert [cell.strip() for cell in lines[3].strip("|").split("|")] == [
        "SP", "0.001", "0.02", "1.0000", "1", "100.0"]


def test_the_preview_stands_a_mesh_on_its_up_axis():
    """A box 4x taller along y than across, seen from the side: with up = y it stands (its
    outline 4x as tall as wide), with up = z it lies; auto takes y for an .obj only."""
    box = trimesh.creation.box(extents=(0.5, 2.0, 0.5))

    def outline(up):
        image = sp_sdf.render_views(box, [(0, 0)], size=200, up=up)[0]
        rows, columns = np.nonzero((image < 0.99).any(axis=2))
        return (rows.max() - rows.min()) / (columns.max() - columns.min())
    assert outline("y") == pytest.approx(4, rel=0.1)
    assert outline("z") == pytest.approx(1 / 4, rel=0.1)
    s = sp_sdf.Settings()
    assert [sp_sdf.preview_up(s, f) for f in ("a.obj", "a.OBJ", "a.ply", "a.xyz")] == ["y", "y", "z", "z"]
    assert sp_sdf.preview_up(sp_sdf.Settings(up="x"), "a.obj") == "x"


def test_the_palette_keeps_a_thin_lines_colour(tmp_path):
    """A field in RdBu_r over most of the picture and a one-pixel limegreen curve (playground2d's
    true curve): after save_with_palette, the curve's pixels are still limegreen."""
    plt = sp_sdf.pyplot()
    fig, ax = plt.subplots(figsize=(6, 6), dpi=100)
    x = np.linspace(-1, 1, 300)
    ax.imshow(np.hypot(*np.meshgrid(x, x)) - 0.5, cmap="RdBu_r", extent=(-1, 1, -1, 1))
    t = np.linspace(0, 2 * np.pi, 400)
    ax.plot(0.7 * np.cos(t), 0.7 * np.sin(t), color="limegreen", lw=1, ls="--")
    fig.savefig(tmp_path / "rgb.png")
    plt.close(fig)
    sp_sdf.save_with_palette(tmp_path / "rgb.png", tmp_path / "palette.png")
    green = np.array([50, 205, 50])
    before, after = (np.asarray(matplotlib.image.imread(tmp_path / name))[..., :3] * 255
                     for name in ("rgb.png", "palette.png"))
    curve = np.abs(before - green).sum(-1) < 10
    assert curve.sum() > 100
    assert np.median(np.abs(after[curve] - green).sum(-1)) < 30
