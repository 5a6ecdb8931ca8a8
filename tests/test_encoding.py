"""The hash encoding and the field, against independent computations."""
import dataclasses
import itertools
import math

import pytest
import torch

import sp_sdf

SMALL = dict(levels=4, features=2, log2_table=10, base_res=4, finest_res=40)


def tcnn_hash(i, j, k, table_size):
    """tiny-cuda-nn's spatial hash with uint32 wrap-around, in plain Python ints."""
    h = ((i * 1) & 0xFFFFFFFF) ^ ((j * 2654435761) & 0xFFFFFFFF) ^ ((k * 805459861) & 0xFFFFFFFF)
    return h % table_size


def test_level_resolutions_reach_the_finest_exactly():
    enc = sp_sdf.HashEncoding(3, levels=16, base_res=16, finest_res=2048)
    res = enc.resolutions
    assert res[0] == 16 and res[-1] == 2048  # floor(16 * b^15) must not round to 2047
    b = math.exp(math.log(2048 / 16) / 15)
    assert all(abs(r - 16 * b ** l) < 1 for l, r in enumerate(res))


def random_encoding(kind=sp_sdf.FastHashEncoding, **kw):
    """A float64 3D encoding with a standard normal table, so that every row counts."""
    enc = kind(3, **{**SMALL, **kw}).double()
    with torch.no_grad():
        enc.table.normal_()
    return enc


def corner_rows(enc, level, cells):
    """Table rows of the 8 corners of the given integer cells at one level, (cells, 8),
    through each encoding's own lookup: the plain one's vertex_row(), the fast one's
    corner_index() (for points at the cells' centres)."""
    res = enc.resolutions[level]
    if not isinstance(enc, sp_sdf.FastHashEncoding):
        corners = torch.tensor(list(itertools.product((0, 1), repeat=3)))
        vertices = (cells[:, None, :] + corners[None]).reshape(-1, 3)
        return (enc.offsets[level] + enc.vertex_row(vertices.unbind(1), res)).view(-1, 8)
    x = (cells.double() + 0.5) / res * 2 - 1
    p = (x.T + 1) / 2 * enc.res[:, None, None]  # (levels, 3, points)
    return enc.corner_index(p.floor().long())[level].T


ENCODINGS = [sp_sdf.HashEncoding, sp_sdf.FastHashEncoding]


@pytest.mark.parametrize("kind", ENCODINGS)
def test_dense_levels_are_collision_free_and_hashed_levels_match_uint32_hash(kind):
    enc = kind(3, **SMALL)
    T = enc.table_size
    assert 0 < enc.n_dense < enc.levels  # the config has both kinds
    sizes = []
    for level in range(enc.levels):
        r = enc.resolutions[level]
        cells = torch.tensor(list(itertools.product(range(r), repeat=3)))
        rows = corner_rows(enc, level, cells)  # (cells, 8), corner c = (cx, cy, cz) bits
        offs = torch.tensor(list(itertools.product((0, 1), repeat=3)))
        verts = (cells[:, None, :] + offs[None]).reshape(-1, 3)
        rows = rows.reshape(-1)
        if level < enc.n_dense:
            assert (r + 1) ** 3 <= T
            # one row per vertex, and distinct vertices get distinct rows
            table = {}
            for v, row in zip(map(tuple, verts.tolist()), rows.tolist()):
                assert table.setdefault(v, row) == row
            assert len(set(table.values())) == len(table) == (r + 1) ** 3
            lo = min(table.values())
            assert max(table.values()) - lo == (r + 1) ** 3 - 1
            sizes.append((lo, (r + 1) ** 3))
        else:
            expected = [tcnn_hash(i, j, k, T) for i, j, k in verts.tolist()]
            offset = rows[0].item() - expected[0]
            assert rows.tolist() == [e + offset for e in expected]
            sizes.append((offset, T))
    # the levels occupy consecutive, disjoint blocks of the table
    for (a, na), (b, _) in zip(sizes, sizes[1:]):
        assert b == a + na
    assert sizes[-1][0] + sizes[-1][1] == enc.table.shape[1]


@pytest.mark.parametrize("kind", ENCODINGS)
def test_forward_matches_a_per_point_reference_on_hashed_levels(kind):
    """Both encodings against a loop in plain Python: per point, per level, the 8
    corners' rows from the uint32 hash (or the dense index), trilinear weights."""
    torch.manual_seed(0)
    enc = random_encoding(kind)
    x = torch.rand(30, 3, dtype=torch.float64) * 2 - 1
    x[0] = torch.tensor([1.0, -1.0, 0.25])  # on the box's faces
    T, table = enc.table_size, enc.table.detach()
    want = torch.zeros(30, enc.levels, 2, dtype=torch.float64)
    start = 0
    for level in range(enc.levels):
        r = enc.resolutions[level]
        dense = (r + 1) ** 3 <= T
        for n, point in enumerate(x.tolist()):
            p = [(c + 1) / 2 * r for c in point]
            lower = [min(math.floor(c), r - 1) for c in p]
            frac = [c - l for c, l in zip(p, lower)]
            for corner in itertools.product((0, 1), repeat=3):
                i, j, k = (l + c for l, c in zip(lower, corner))
                row = i + j * (r + 1) + k * (r + 1) ** 2 if dense else tcnn_hash(i, j, k, T)
                w = math.prod(f if c else 1 - f for f, c in zip(frac, corner))
                want[n, level] += w * table[:, start + row]
        start += (r + 1) ** 3 if dense else T
    # (N, E), feature f of level l in column f * levels + l
    assert torch.allclose(enc(x).reshape(30, 2, enc.levels).transpose(1, 2), want, atol=1e-12)


@pytest.mark.parametrize("kind", ENCODINGS)
def test_a_linear_table_is_reproduced_exactly(kind):
    """Fill every vertex with a linear function of its position: (tri)linear
    interpolation must give that function back at any point (all levels dense)."""
    enc = kind(3, levels=3, features=2, log2_table=14, base_res=4, finest_res=16).double()
    assert enc.n_dense == enc.levels
    a = torch.tensor([[0.3, -1.2, 0.7], [2.0, 0.5, -0.4]], dtype=torch.float64)  # feature f = a_f . x + b_f
    b = torch.tensor([0.1, -0.3], dtype=torch.float64)
    with torch.no_grad():
        start = 0
        for level in range(enc.levels):
            r = enc.resolutions[level]
            for i, j, k in itertools.product(range(r + 1), repeat=3):
                pos = torch.tensor([i, j, k], dtype=torch.float64) / r * 2 - 1
                enc.table[:, start + i + j * (r + 1) + k * (r + 1) ** 2] = a @ pos + b
            start += (r + 1) ** 3
    x = torch.rand(500, 3, dtype=torch.float64) * 2 - 1
    x[0] = 1.0  # the far corner of the box
    x[1] = -1.0
    got = enc(x).reshape(-1, 2, enc.levels).transpose(1, 2)  # (N, levels, features)
    want = (x @ a.T + b)[:, None, :].expand_as(got)
    assert torch.allclose(got, want, atol=1e-12)


@pytest.mark.parametrize("kind,smoothstep", [(k, s) for k in ENCODINGS for s in (False, True)])
def test_encoding_gradcheck_and_gradgradcheck(kind, smoothstep):
    torch.manual_seed(0)
    enc = random_encoding(kind, smoothstep=smoothstep)
    x = (torch.rand(6, 3, dtype=torch.float64) * 1.8 - 0.9).requires_grad_()
    assert torch.autograd.gradcheck(enc, (x,), eps=1e-7, atol=1e-5)
    assert torch.autograd.gradgradcheck(enc, (x,), eps=1e-7, atol=1e-5)
    # with respect to the table as well (the eikonal loss needs d/dtable of grad_x), on a
    # table small enough for numerical Jacobians: one dense level and one hashed level (fast_mode
    # compares one random projection of each Jacobian, numerical against analytic)
    tiny = kind(3, levels=2, features=2, log2_table=6, base_res=2, finest_res=6,
                smoothstep=smoothstep).double()
    assert tiny.n_dense == 1
    with torch.no_grad():
        tiny.table.normal_()
    fn = lambda tab, pts: torch.func.functional_call(tiny, {"table": tab}, (pts,))
    assert torch.autograd.gradgradcheck(fn, (tiny.table.detach().requires_grad_(), x[:3]),
                                        eps=1e-7, atol=1e-5, fast_mode=True)


@pytest.mark.parametrize("kind", ENCODINGS)
def test_encoding_in_2d(kind):
    enc = kind(2, levels=3, features=1, log2_table=12, base_res=4, finest_res=16).double()
    with torch.no_grad():  # f(vertex) = 2 x - y + 0.5, dense index i + j (r + 1)
        start = 0
        for level in range(3):
            r = enc.resolutions[level]
            for i, j in itertools.product(range(r + 1), repeat=2):
                enc.table[:, start + i + j * (r + 1)] = 2 * (i / r * 2 - 1) - (j / r * 2 - 1) + 0.5
            start += (r + 1) ** 2
    x = torch.rand(100, 2, dtype=torch.float64) * 2 - 1
    assert torch.allclose(enc(x), (2 * x[:, 0] - x[:, 1] + 0.5)[:, None].expand(-1, 3), atol=1e-12)


@pytest.mark.parametrize("kind", ENCODINGS)
def test_gradient_is_not_zero_on_grid_vertices(kind):
    """floor/ceil corners would give a zero gradient where x * res is an integer."""
    enc = kind(3, levels=1, features=1, log2_table=12, base_res=4, finest_res=4).double()
    with torch.no_grad():
        r = 4
        for i, j, k in itertools.product(range(r + 1), repeat=3):
            enc.table[:, i + j * (r + 1) + k * (r + 1) ** 2] = float(i)  # f = i, df/dx = r / 2
    x = torch.tensor([[0.5, 0.0, -0.5]], dtype=torch.float64, requires_grad=True)  # on vertices
    (g,) = torch.autograd.grad(enc(x).sum(), x)
    assert torch.allclose(g, torch.tensor([[2.0, 0.0, 0.0]], dtype=torch.float64))


def small_settings(**kw):
    return sp_sdf.Settings(**{**SMALL, "hidden": 16, **kw})


def perturbed_field(dim=3, scale=0.3, fast=True, **kw):
    """A small float64 field away from its initialisation, so that every path matters."""
    torch.manual_seed(0)
    field = sp_sdf.make_field(small_settings(fast=fast, **kw), dim=dim).double()
    with torch.no_grad():  # geometric init zeroes the encoding's weights: undo that
        field.encoding.table.normal_()
        for p in field.parameters():
            p.add_(scale * torch.randn_like(p))
    return field


@pytest.mark.parametrize("fast", [False, True])
@pytest.mark.parametrize("activation,skip", [("softplus", 0), ("softplus", 2), ("relu", 0)])
def test_field_gradcheck_and_gradgradcheck(activation, skip, fast):
    field = perturbed_field(scale=0.1, activation=activation, layers=2, skip=skip, fast=fast)
    x = (torch.rand(5, 3, dtype=torch.float64) * 1.8 - 0.9).requires_grad_()
    assert torch.autograd.gradcheck(field, (x,), eps=1e-7, atol=1e-5)
    if activation == "softplus":  # ReLU's second derivative is zero almost everywhere: still fine,
        assert torch.autograd.gradgradcheck(field, (x,), eps=1e-7, atol=1e-5)  # but kinks break FD


@pytest.mark.parametrize("fast", [False, True])
def test_sp_gradient_is_taken_at_the_clean_point_through_the_encoding(fast):
    """With SP, f(x) = MLP(x, enc(x + noise)): grad f must include the encoding's path,
    and the mirror's slope where x + noise left the box. Central differences of f with
    the same noise."""
    field = perturbed_field(fast=fast)
    x = torch.rand(4, 3, dtype=torch.float64) * 1.6 - 0.8
    x[0] = torch.tensor([0.99, 0.0, -0.99])
    noise = sp_sdf.sp_noise(x, 0.01)
    noise[0] = torch.tensor([0.05, 0.013, -0.05])  # its query is mirrored at two walls
    f, g = field.sdf_and_grad(x, noise)
    assert torch.allclose(f, field(x, noise))
    eps = 1e-6
    for k in range(3):
        e = torch.zeros(3, dtype=torch.float64)
        e[k] = eps
        fd = (field(x + e, noise) - field(x - e, noise)) / (2 * eps)
        assert torch.allclose(g[:, k], fd.detach(), atol=1e-5)
    # and the encoding's part is not negligible: without it the gradient differs
    xx = x.clone().requires_grad_()
    q = sp_sdf.reflect_into_box(x + noise)[0]  # a constant: the MLP's path only
    mlp_only = torch.cat([xx, field.encoding(q)], 1)
    h = mlp_only
    for layer in field.hidden:
        h = field.act(layer(h))
    (g_mlp_only,) = torch.autograd.grad(field.out(h).sum(), xx)
    assert (g_mlp_only - g).abs().max() > 0.1


@pytest.mark.parametrize("radius,activation", [(0.5, "softplus"), (0.3, "softplus"), (0.5, "relu")])
def test_initial_field_is_a_sphere_sdf(radius, activation):
    """Geometric initialisation is exact only in expectation over the random hidden
    weights, so average the fields of 8 initialisations: along 300 rays from the
    centre their mean is the sphere's SDF r - radius to within 0.05 on average (0.024
    measured), crosses zero once, near the radius, with slope ~1. A single field is a
    blob of the right size and sign, off by about 0.1 on average (at most 0.12 in these
    8 seeds), a fine start for training. The table is small and fixed here: it draws
    its random numbers before the MLP, so its size would change the seeds' weights."""
    rng = torch.Generator().manual_seed(1)
    rays = torch.nn.functional.normalize(torch.randn(300, 3, generator=rng), dim=1)
    r = torch.linspace(0.05, 1, 96)
    d = r[None, :] - radius  # the sphere's SDF along each ray
    fields = []
    for seed in range(8):
        torch.manual_seed(seed)
        s = sp_sdf.Settings(init_radius=radius, activation=activation, log2_table=10)
        field = sp_sdf.SDFField(s)
        assert (field.hidden[0].weight[:, 3:] == 0).all()  # the encoding adds nothing yet
        with torch.no_grad():
            fields.append(field((rays[:, None, :] * r[None, :, None]).reshape(-1, 3)).view(300, -1))
    fields = torch.stack(fields)
    each = (fields - d).abs().mean((1, 2))
    assert (each < 0.2).all(), each
    f = fields.mean(0)
    assert (f - d).abs().mean() < 0.05, (f - d).abs().mean()
    crossings = (torch.sign(f[:, 1:]) != torch.sign(f[:, :-1])).sum(1)
    assert (crossings == 1).all()
    zero = r[(f < 0).sum(1)]
    assert (zero - radius).abs().max() < 0.12
    slope = (f[:, -1] - f[:, 48]) / (r[-1] - r[48])
    assert ((0.75 < slope) & (slope < 1.25)).all()


@pytest.mark.parametrize("smoothstep", [False, True])
def test_encoding_jacobian_matches_autograd(smoothstep):
    torch.manual_seed(0)
    enc = random_encoding(smoothstep=smoothstep)
    x = torch.rand(12, 3, dtype=torch.float64) * 2.4 - 1.2  # some outside the box: clamped, slope 0
    x[0] = torch.tensor([1.0, -1.0, 0.5])  # on the box's faces and on grid vertices
    features, jac = enc.columns(x, jacobian=True)
    full = torch.autograd.functional.jacobian(enc.columns, x)  # (E, N, N, 3): each point's block
    want = torch.stack([full[:, n, n, :] for n in range(len(x))], 1).permute(2, 0, 1)
    assert torch.allclose(features, enc(x).T) and jac.shape == (3, enc.out_dim, 12)
    assert torch.allclose(jac, want, atol=1e-10)
    assert (jac[:, :, (x.abs() > 1).any(1)] == 0).any() and jac.abs().max() > 1


@pytest.mark.parametrize("dim,smoothstep", [(3, False), (3, True), (2, False), (1, False)])
def test_table_gradient_written_out_matches_autograd(dim, smoothstep):
    """Training takes the table's gradient from Interpolate.backward(); autograd,
    retracing the forward pass (x requiring a gradient makes the encoding use plain
    autograd), must find the same for any gradients arriving at features and Jacobian."""
    torch.manual_seed(0)
    log2_table = {1: 5, 2: 8, 3: 9}[dim]  # dense and hashed levels in every dimension
    enc = sp_sdf.FastHashEncoding(dim, levels=5, features=3, log2_table=log2_table, base_res=2,
                                  finest_res=40, smoothstep=smoothstep).double()
    assert 0 < enc.n_dense < enc.levels
    with torch.no_grad():
        enc.table.normal_()
    x = torch.rand(64, dim, dtype=torch.float64) * 2.2 - 1.1  # some clamped at the walls
    features, jac = enc.columns(x, jacobian=True)
    assert features.grad_fn.name() == "InterpolateBackward"  # the written-out path
    g_features, g_jac = torch.randn_like(features), torch.randn_like(jac)
    (ours,) = torch.autograd.grad((features * g_features).sum() + (jac * g_jac).sum(), enc.table)
    features, jac = enc.columns(x.clone().requires_grad_(), jacobian=True)
    assert features.grad_fn.name() != "InterpolateBackward"
    (want,) = torch.autograd.grad((features * g_features).sum() + (jac * g_jac).sum(), enc.table)
    assert want.abs().max() > 1 and torch.allclose(ours, want, atol=1e-12)


def test_weight_norm_starts_from_the_same_field_and_trains_row_lengths():
    """With weight normalisation the field starts as without it; training then moves each
    row's length g and direction V of every layer: after a step that changes only g, each
    row of W has length g, whatever V is. --preset paper turns it on."""
    s = small_settings(layers=3, skip=2)
    torch.manual_seed(0)
    plain = sp_sdf.SDFField(s)
    torch.manual_seed(0)
    normed = sp_sdf.SDFField(dataclasses.replace(s, weight_norm=True))
    x = torch.rand(50, 3) * 2 - 1
    assert torch.allclose(normed(x), plain(x), atol=1e-6)
    for layer in [*normed.hidden, normed.out]:
        g, v = layer.parametrizations.weight.original0, layer.parametrizations.weight.original1
        with torch.no_grad():
            g.mul_(torch.rand_like(g) + 0.5)
            v.mul_(3.0)
        assert torch.allclose(layer.weight.norm(dim=1), g.flatten(), rtol=1e-5)
    assert not torch.allclose(normed(x), plain(x), atol=1e-3)
    paper = sp_sdf.parse_args(["x.xyz", "--preset", "paper"])[0]["run"]
    assert paper.weight_norm and not sp_sdf.Settings().weight_norm


def both_fields(dim=3, **kw):
    """The plain and the fast field with the same parameters, away from their start."""
    plain, fast = perturbed_field(dim, fast=False, **kw), perturbed_field(dim, fast=True, **kw)
    assert type(plain) is sp_sdf.SDFField and type(fast) is sp_sdf.FastSDFField
    for a, b in zip(plain.state_dict().values(), fast.state_dict().values()):
        assert torch.equal(a, b)
    return plain, fast


@pytest.mark.parametrize("dim,activation,skip,smoothstep,alpha,weight_norm", [
    (3, "softplus", 0, False, 0.0, False), (3, "softplus", 0, False, 0.3, False),
    (3, "softplus", 2, True, 0.3, False), (3, "relu", 0, False, 0.3, False), (3, "relu", 3, False, 0.0, False),
    (3, "softplus", 2, False, 0.3, True), (2, "softplus", 0, False, 0.2, False),
    (1, "softplus", 0, False, 0.2, False), (1, "softplus", 0, False, 0.0, False)])
def test_fast_field_computes_what_the_plain_one_does(dim, activation, skip, smoothstep, alpha, weight_norm):
    """FastSDFField (written-out gradients, one gather, Interpolate) against SDFField
    (a loop over levels, nn.Linear, autograd with create_graph): the same f, grad f,
    loss (6) and gradient of the loss with respect to every parameter. alpha = 0.3
    mirrors many noisy queries at the walls."""
    # 2^5 rows: the finer levels are hashed in 1D too
    plain, fast = both_fields(dim, activation=activation, layers=3, skip=skip, smoothstep=smoothstep,
                              weight_norm=weight_norm, log2_table=5 if dim == 1 else SMALL["log2_table"])
    assert 0 < fast.encoding.n_dense < fast.encoding.levels
    s = sp_sdf.Settings()
    x = torch.rand(40, dim, dtype=torch.float64) * 2.4 - 1.2  # some beyond the walls, clamped
    x[0] = 1.0  # on the walls
    normals = torch.nn.functional.normalize(torch.randn(20, dim, dtype=torch.float64), dim=1)
    noise = sp_sdf.sp_noise(x, alpha) if alpha > 0 else None
    (f_plain, grad_plain), (f_fast, grad_fast) = plain.sdf_and_grad(x, noise), fast.sdf_and_grad(x, noise)
    assert torch.allclose(f_fast, f_plain, atol=1e-12) and torch.allclose(fast(x, noise), f_plain, atol=1e-12)
    # 1e-7: Softplus's slope is the logistic function here, and 1 in PyTorch past beta z = 20
    assert torch.allclose(grad_fast, grad_plain, atol=1e-7)
    assert grad_plain.abs().max() > 1  # a real test: the perturbed field is far from flat
    loss_plain = sum(sp_sdf.loss_terms(s, f_plain, grad_plain, normals, 20).values())
    loss_fast = sum(sp_sdf.loss_terms(s, f_fast, grad_fast, normals, 20).values())
    assert loss_fast.item() == pytest.approx(loss_plain.item(), rel=1e-9)
    for a, b in zip(torch.autograd.grad(loss_fast, list(fast.parameters())),
                    torch.autograd.grad(loss_plain, list(plain.parameters()))):
        assert torch.allclose(a, b, rtol=1e-6, atol=1e-7 * b.abs().max())
