"""Build the shipped test shapes of sp-sdf, with exact ground truth.

Every shape is an analytic signed distance function (SDF) written in numpy:
negative inside, positive outside, zero on the surface.  For each shape this
script

  1. evaluates the SDF on a regular grid and extracts the zero level set with
     marching cubes (skimage)                         -> shapes/NAME_gt.ply
  2. samples points uniformly on that mesh (fixed seed) and gives every point
     the normalised gradient of the analytic SDF as its outward normal
                                                      -> shapes/NAME.xyz
     (SIREN format: one point per line, "x y z nx ny nz")

Run it from the repository root:

    python shapes/make_shapes.py                  # all shapes into shapes/
    python shapes/make_shapes.py --only sphere    # just one (or a few) shapes
    python shapes/make_shapes.py --out /tmp/s     # somewhere else
    python shapes/make_shapes.py --previews       # also write previews/NAME.png

The output is deterministic: running it twice writes byte-identical files.
Other code can use the analytic SDFs directly:

    sys.path.insert(0, "shapes"); import make_shapes
    shape = make_shapes.SHAPES["creature"]
    d = shape.sdf(points)          # points: (N, 3) array  ->  (N,) distances

Coordinates: every shape lies inside [-0.9, 0.9]^3.  sp_sdf.py rescales its
input so that the bounding-box diagonal is 1.9, so a part of radius r here
ends up with radius roughly r * 1.9 / diagonal (see README.md).
"""

import argparse
import os
import sys
import time
from collections import namedtuple
from functools import lru_cache

import numpy as np
import trimesh
from scipy.spatial import cKDTree
from skimage import measure

HERE = os.path.dirname(os.path.abspath(__file__))


# ---------------------------------------------------------------------------
# SDF primitives.  p is always an (N, 3) array of points, the result is (N,).
# ---------------------------------------------------------------------------

def length(v):
    """Euclidean length along the last axis."""
    return np.sqrt(np.sum(v * v, axis=-1))


def sd_sphere(p, center, r):
    """Sphere of radius r (exact SDF)."""
    return length(p - np.asarray(center)) - r


def sd_capsule(p, a, b, r):
    """All points within distance r of the segment a-b (exact SDF).
    a and b may be single points (3,) or one endpoint per point (N, 3)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    pa, ba = p - a, b - a
    t = np.clip(np.sum(pa * ba, -1) / np.sum(ba * ba, -1), 0.0, 1.0)
    return length(pa - ba * t[..., None]) - r


def sd_tapered_capsule(p, a, b, ra, rb):
    """Capsule whose radius goes linearly from ra at a to rb at b.
    Not an exact distance (a bound), but its zero set is the cone with
    spherical caps and its gradient is the true surface normal."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    pa, ba = p - a, b - a
    t = np.clip(np.sum(pa * ba, -1) / np.sum(ba * ba, -1), 0.0, 1.0)
    return length(pa - ba * t[..., None]) - (ra + (rb - ra) * t)


def sd_box(p, center, half):
    """Axis-aligned box with half side lengths `half` (exact SDF, sharp edges)."""
    q = np.abs(p - np.asarray(center)) - np.asarray(half)
    outside = length(np.maximum(q, 0.0))
    inside = np.minimum(np.max(q, axis=-1), 0.0)
    return outside + inside


def sd_round_box(p, center, half, r):
    """Box with edges rounded by radius r; `half` includes the rounding."""
    return sd_box(p, center, np.asarray(half) - r) - r


def sd_infinite_cylinder(p, point, direction, r):
    """Infinite cylinder of radius r around the line point + s*direction."""
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    q = p - np.asarray(point)
    return length(q - np.outer(q @ d, d)) - r


def sd_slot(p, a, b, r, axis):
    """Through-slot (a stadium shape, i.e. a 2D capsule) extruded infinitely
    along coordinate `axis`: a capsule that ignores that coordinate."""
    p, a, b = p.copy(), np.array(a, float), np.array(b, float)
    p[:, axis] = a[axis] = b[axis] = 0.0
    return sd_capsule(p, a, b, r)


def sd_half_space(p, point, normal):
    """Half space {x : (x - point) . normal <= 0} (exact SDF)."""
    n = np.asarray(normal, float)
    return (p - np.asarray(point)) @ (n / np.linalg.norm(n))


def sd_tube(p, polyline, tree, r):
    """Tube of radius r around a closed polyline (exact for a dense polyline).
    The KD-tree finds the nearest polyline vertex; the true closest point is
    then on one of the two segments that meet at that vertex."""
    _, i = tree.query(p)
    n = len(polyline)
    before = sd_capsule(p, polyline[i - 1], polyline[i], 0.0)
    after = sd_capsule(p, polyline[i], polyline[(i + 1) % n], 0.0)
    return np.minimum(before, after) - r


# ---------------------------------------------------------------------------
# Combining SDFs.
# ---------------------------------------------------------------------------

def smin(a, b, k):
    """Smooth union (polynomial smooth min): like min(a, b) but blends the two
    surfaces over a fillet of size about k where they are closer than k."""
    h = np.maximum(k - np.abs(a - b), 0.0) / k
    return np.minimum(a, b) - h * h * k * 0.25


def smax(a, b, k):
    """Smooth intersection (the mirror image of smin)."""
    return -smin(-a, -b, k)


def union(*ds):
    """Hard union: sharp creases where surfaces meet."""
    return np.min(np.stack(ds), axis=0)


def subtract(a, b):
    """a with b cut away (sharp edges)."""
    return np.maximum(a, -b)


# ---------------------------------------------------------------------------
# The shapes.
# ---------------------------------------------------------------------------

def sdf_sphere(p):
    """A plain sphere."""
    return sd_sphere(p, (0.0, 0.0, 0.0), 0.6)


def creature_leg(p, hip, knee, foot, r_hip, r_knee, r_foot):
    """One leg: thigh + shin (tapered capsules) and a small forward paw."""
    thigh = sd_tapered_capsule(p, hip, knee, r_hip, r_knee)
    shin = sd_tapered_capsule(p, knee, foot, r_knee, r_foot)
    paw = sd_capsule(p, foot, np.add(foot, (0.05, 0.0, -0.005)), r_foot + 0.005)
    return smin(smin(thigh, shin, 0.02), paw, 0.02)


def sdf_creature(p):
    """A four-legged animal looking towards +x, standing on its feet (-z).
    Legs are thin and the left and right legs are close together, so there are
    narrow gaps between them; the ears and the tail are thin protrusions."""
    # torso: thicker at the chest than at the hips
    body = sd_tapered_capsule(p, (-0.30, 0, 0.04), (0.26, 0, 0.08), 0.17, 0.19)
    neck = sd_tapered_capsule(p, (0.30, 0, 0.12), (0.48, 0, 0.32), 0.10, 0.075)
    head = sd_sphere(p, (0.52, 0, 0.36), 0.12)
    snout = sd_tapered_capsule(p, (0.56, 0, 0.34), (0.74, 0, 0.29), 0.085, 0.05)
    d = smin(smin(body, neck, 0.08), smin(head, snout, 0.06), 0.06)

    # two pointed ears (the thinnest parts of the animal)
    for side in (-1, 1):
        ear = sd_tapered_capsule(p, (0.49, 0.06 * side, 0.43),
                                 (0.45, 0.13 * side, 0.62), 0.04, 0.022)
        d = smin(d, ear, 0.03)

    # a curled-up tail: a chain of tapered capsules getting thinner
    tail_pts = [(-0.40, 0, 0.10), (-0.58, 0, 0.18), (-0.70, 0, 0.34),
                (-0.72, 0, 0.50), (-0.65, 0, 0.60)]
    tail_r = [0.045, 0.036, 0.030, 0.025, 0.022]
    tail = np.inf
    for i in range(len(tail_pts) - 1):
        seg = sd_tapered_capsule(p, tail_pts[i], tail_pts[i + 1],
                                 tail_r[i], tail_r[i + 1])
        tail = np.minimum(tail, seg)
    d = smin(d, tail, 0.03)

    # four legs at y = +-0.068: the gap between the left and right legs is only
    # ~0.03 wide just under the belly and ~0.05 from the knees down.
    # They are joined with a hard min among themselves (so the gap stays open)
    # and then blended into the body.
    legs = np.inf
    for x, bend in ((0.20, 0.03), (-0.26, -0.04)):      # front, back
        for side in (-1, 1):
            y = 0.068 * side
            leg = creature_leg(p, (x, y, 0.0), (x + bend, y, -0.30),
                               (x, y, -0.60), 0.06, 0.042, 0.035)
            legs = np.minimum(legs, leg)
    return smin(d, legs, 0.05)


def sdf_cage(p):
    """A hollow ball (wall thickness 0.07) with 14 round windows: 6 big ones
    facing the axes and 8 smaller ones facing the cube corners.  The inside is
    empty but enclosed, which invites floating blobs; genus = 14 - 1 = 13."""
    r_mid, half_thick = 0.685, 0.035
    shell = np.abs(length(p) - r_mid) - half_thick       # thin spherical shell
    d = shell
    # each infinite cylinder through the centre cuts two opposite windows
    for axis in np.eye(3):
        d = smax(d, -sd_infinite_cylinder(p, (0, 0, 0), axis, 0.32), 0.02)
    for sy in (-1, 1):
        for sz in (-1, 1):
            d = smax(d, -sd_infinite_cylinder(p, (0, 0, 0), (1, sy, sz), 0.21), 0.02)
    return d


# comb: 10 thin teeth, the gaps between them widen from 0.02 to 0.10
COMB_TOOTH_WIDTH = 0.06
COMB_GAPS = [0.02, 0.03, 0.04, 0.05, 0.06, 0.07, 0.08, 0.09, 0.10]


def comb_tooth_centers():
    """x coordinates of the comb teeth, centred around x = 0."""
    x, centers = 0.0, []
    for gap in [0.0] + COMB_GAPS:
        x += gap + (COMB_TOOTH_WIDTH if centers else 0.0)
        centers.append(x)
    return np.array(centers) - np.mean([centers[0], centers[-1]])


def sdf_comb(p):
    """A comb: a rounded bar (the spine) with 10 thin flat teeth (0.05 thick).
    The narrowest gaps invite false surfaces that bridge neighbouring teeth."""
    spine = sd_round_box(p, (0, 0, 0.36), (0.66, 0.05, 0.11), 0.03)
    teeth = np.inf
    for x in comb_tooth_centers():
        tooth = sd_round_box(p, (x, 0, -0.10), (COMB_TOOTH_WIDTH / 2, 0.025, 0.38), 0.02)
        teeth = np.minimum(teeth, tooth)          # hard min: gaps stay open
    return smin(spine, teeth, 0.02)


# trefoil knot: the (2, 3) torus knot around a torus of radii R and A
KNOT_R, KNOT_A, KNOT_TUBE = 0.5, 0.16, 0.10


@lru_cache(maxsize=1)
def knot_polyline(n=4000):
    """A dense closed polyline along the trefoil curve, and a KD-tree on it."""
    t = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    ring = KNOT_R + KNOT_A * np.cos(3 * t)
    pts = np.stack([ring * np.cos(2 * t), ring * np.sin(2 * t),
                    KNOT_A * np.sin(3 * t)], axis=1)
    return pts, cKDTree(pts)


def sdf_knot(p):
    """A tube of radius 0.10 around a trefoil knot.  Where the strands cross
    they are only 2 * 0.16 - 2 * 0.10 = 0.12 apart."""
    pts, tree = knot_polyline()
    return sd_tube(p, pts, tree, KNOT_TUBE)


def sdf_torus(p):
    """A ring (exact SDF): its hole, 0.7 across, is empty space around the centre,
    where a fit's initial sphere sits, that the fit has to keep empty."""
    ring = np.hypot(np.hypot(p[:, 0], p[:, 1]) - 0.5, p[:, 2])
    return ring - 0.15


def sdf_bracket(p):
    """An L-shaped mounting bracket with sharp edges: a base plate and an
    upright plate (both 0.12 thick), a triangular stiffening rib (0.08 thick),
    two round holes in each plate and one slot in the base: genus 5."""
    base = sd_box(p, (0, 0, -0.44), (0.70, 0.45, 0.06))
    upright = sd_box(p, (0, 0.39, 0.0), (0.70, 0.06, 0.50))
    # rib: a thin box cut along the diagonal from (y, z) = (-0.15, -0.38)
    # to (0.33, 0.35) so that it keeps the triangle in the inner corner
    rib = sd_box(p, (0, 0.10, -0.03), (0.04, 0.26, 0.38))
    rib = np.maximum(rib, sd_half_space(p, (0, -0.15, -0.38), (0, -0.73, 0.48)))
    d = union(base, upright, rib)
    holes = union(
        sd_infinite_cylinder(p, (-0.45, -0.15, 0), (0, 0, 1), 0.08),   # base
        sd_infinite_cylinder(p, (0.45, -0.15, 0), (0, 0, 1), 0.08),    # base
        sd_slot(p, (-0.15, -0.30, 0), (0.15, -0.30, 0), 0.06, axis=2),  # base
        sd_infinite_cylinder(p, (-0.40, 0, 0.20), (0, 1, 0), 0.08),    # upright
        sd_infinite_cylinder(p, (0.40, 0, 0.20), (0, 1, 0), 0.08),     # upright
    )
    return subtract(d, holes)


# Every shipped shape: SHAPES[name].sdf, .description, .genus (of the closed
# surface, which is one connected piece), .n_points (in the .xyz file),
# .voxel (grid spacing for the ground-truth mesh, chosen so that each .ply is
# about 1.1 MB and all of shapes/ stays under 17 MB), .bounds (box the grid
# covers; the shape must not touch it).
Shape = namedtuple("Shape", "sdf description genus n_points voxel bounds")

SHAPES = {
    "sphere": Shape(sdf_sphere, "smoke test: a plain sphere of radius 0.6",
                    0, 5000, 0.035, ((-0.7,) * 3, (0.7,) * 3)),
    "creature": Shape(sdf_creature, "four-legged animal: thin legs with narrow "
                      "gaps between them, thin ears and tail", 0, 30000, 0.010,
                      ((-0.85, -0.25, -0.72), (0.85, 0.25, 0.70))),
    "cage": Shape(sdf_cage, "hollow ball with 14 windows: high genus, thin "
                  "walls, an enclosed empty inside", 13, 30000, 0.0188,
                  ((-0.78,) * 3, (0.78,) * 3)),
    "comb": Shape(sdf_comb, "comb with 10 thin teeth, gaps widening from 0.02 "
                  "to 0.10", 0, 30000, 0.0093,
                  ((-0.74, -0.09, -0.54), (0.74, 0.09, 0.53))),
    "knot": Shape(sdf_knot, "trefoil knot tube, strands pass close to each "
                  "other", 1, 30000, 0.015,
                  ((-0.82, -0.82, -0.32), (0.82, 0.82, 0.32))),
    "torus": Shape(sdf_torus, "ring of radius 0.5 and thickness 0.3: a hole in the "
                   "middle", 1, 20000, 0.012, ((-0.7, -0.7, -0.2), (0.7, 0.7, 0.2))),
    "bracket": Shape(sdf_bracket, "L-bracket with holes, a slot and a rib: "
                     "sharp edges and corners", 5, 30000, 0.0147,
                     ((-0.76, -0.51, -0.56), (0.76, 0.51, 0.56))),
}


# ---------------------------------------------------------------------------
# Meshing, sampling, writing.
# ---------------------------------------------------------------------------

def sdf_on_grid(sdf, bounds, voxel):
    """Evaluate sdf on a regular grid covering `bounds`; returns (values, origin).
    The grid origin is shifted by a fraction of a voxel so that no grid point
    falls exactly on the (often axis-aligned) surface."""
    lo, hi = np.array(bounds[0], float), np.array(bounds[1], float)
    origin = lo - 2 * voxel + 0.1234 * voxel
    counts = np.ceil((hi - lo) / voxel).astype(int) + 5
    axes = [origin[i] + voxel * np.arange(counts[i]) for i in range(3)]
    values = np.empty(counts, dtype=np.float32)
    yy, zz = np.meshgrid(axes[1], axes[2], indexing="ij")
    for i, x in enumerate(axes[0]):      # one x-slice at a time: little memory
        p = np.stack([np.full(yy.size, x), yy.ravel(), zz.ravel()], axis=1)
        values[i] = sdf(p).reshape(yy.shape)
    return values, origin


def sdf_normals(sdf, p, eps=1e-5):
    """Outward unit normals: the normalised central-difference gradient."""
    grad = np.zeros_like(p)
    for i in range(3):
        step = np.zeros(3)
        step[i] = eps
        grad[:, i] = sdf(p + step) - sdf(p - step)
    return grad / np.linalg.norm(grad, axis=1, keepdims=True)


def genus_of(mesh):
    """Genus of a closed connected surface from its Euler characteristic."""
    return (2 - mesh.euler_number) // 2


def build_mesh(shape):
    """Marching cubes on the analytic SDF -> one watertight trimesh.Trimesh."""
    values, origin = sdf_on_grid(shape.sdf, shape.bounds, shape.voxel)
    border = np.concatenate([values[[0, -1]].ravel(), values[:, [0, -1]].ravel(),
                             values[:, :, [0, -1]].ravel()])
    assert border.min() > 0, "shape touches the grid border: enlarge bounds"
    verts, faces, _, _ = measure.marching_cubes(values, level=0.0,
                                                spacing=(shape.voxel,) * 3)
    mesh = trimesh.Trimesh(verts + origin, faces, process=True)
    # keep the largest connected piece (every shipped shape has exactly one)
    pieces = mesh.split(only_watertight=False)
    mesh = max(pieces, key=lambda m: len(m.faces))
    if mesh.volume < 0:                   # make face normals point outward
        mesh.invert()
    return mesh, len(pieces)


def sample_points(shape, mesh, seed=0):
    """Uniform random points on the mesh + analytic normals, as an (N, 6) array."""
    points, _ = trimesh.sample.sample_surface(mesh, shape.n_points, seed=seed)
    return np.hstack([points, sdf_normals(shape.sdf, points)])


def write_xyz(path, data):
    """SIREN point cloud format: 'x y z nx ny nz' per line, fixed precision."""
    np.savetxt(path, data, fmt="%.6f %.6f %.6f %.5f %.5f %.5f")


def make_shape(name, out_dir):
    """Build NAME_gt.ply and NAME.xyz for one shape; returns a summary dict."""
    shape = SHAPES[name]
    start = time.time()
    mesh, n_pieces = build_mesh(shape)
    if n_pieces != 1:
        print(f"  note: {name}: dropped {n_pieces - 1} small component(s)")
    assert mesh.is_watertight, f"{name}: mesh is not watertight"
    assert genus_of(mesh) == shape.genus, \
        f"{name}: genus {genus_of(mesh)}, documented {shape.genus}"

    ply_path = os.path.join(out_dir, f"{name}_gt.ply")
    with open(ply_path, "wb") as f:
        f.write(trimesh.exchange.ply.export_ply(
            mesh, encoding="binary", vertex_normal=False, include_attributes=False))
    xyz_path = os.path.join(out_dir, f"{name}.xyz")
    write_xyz(xyz_path, sample_points(shape, mesh))
    return dict(name=name, genus=genus_of(mesh), vertices=len(mesh.vertices),
                faces=len(mesh.faces), points=shape.n_points,
                ply_kb=os.path.getsize(ply_path) / 1024,
                xyz_kb=os.path.getsize(xyz_path) / 1024,
                seconds=time.time() - start)


# ---------------------------------------------------------------------------

def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default=HERE, help="output folder (default: shapes/)")
    parser.add_argument("--only", nargs="+", choices=sorted(SHAPES), metavar="NAME",
                        help="build only these shapes: " + ", ".join(SHAPES))
    parser.add_argument("--previews", action="store_true",
                        help="also render OUT/previews/NAME.png")
    args = parser.parse_args(argv)

    os.makedirs(args.out, exist_ok=True)
    if args.previews:  # drawn by sp_sdf.py's previewer, as its own outputs are
        sys.path.insert(0, os.path.dirname(HERE))
        import sp_sdf
    total = time.time()
    for name in args.only or SHAPES:
        info = make_shape(name, args.out)
        print("{name:9s} genus {genus:2d}  {points:6d} points  {vertices:6d} verts  "
              "ply {ply_kb:6.0f} KB  xyz {xyz_kb:6.0f} KB  {seconds:5.1f} s".format(**info))
        if args.previews:
            os.makedirs(os.path.join(args.out, "previews"), exist_ok=True)
            mesh = trimesh.load(os.path.join(args.out, f"{name}_gt.ply"))
            title = f"{name} (genus {SHAPES[name].genus})"
            sp_sdf.render_preview(mesh, os.path.join(args.out, "previews", f"{name}.png"), title)
    print(f"total {time.time() - total:.1f} s")


if __name__ == "__main__":
    main()
