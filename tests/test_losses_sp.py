"""Losses on analytic fields, and the SP schedules and noise, against hand-computed values."""
import copy
import dataclasses
import math

import pytest
import torch

import sp_sdf

R = 0.5


def sphere(x, scale=1.0, shift=0.0):
    """f = scale * (|x| - R) + shift and its exact gradient."""
    r = x.norm(dim=1)
    return scale * (r - R) + shift, scale * x / r[:, None]


@pytest.fixture
def samples():
    torch.manual_seed(0)
    n = torch.nn.functional.normalize(torch.randn(4000, 3), dim=1)
    return n * R, n, torch.rand(4000, 3) * 2 - 1  # surface points, their normals, off-surface points


def test_losses_vanish_on_the_exact_sdf(samples):
    on, normals, off = samples
    f_on, g_on = sphere(on)
    f_off, g_off = sphere(off)
    assert sp_sdf.surface_loss(f_on) < 1e-6
    assert sp_sdf.normal_loss(g_on, normals) < 1e-6
    assert sp_sdf.eikonal_loss(torch.cat([g_on, g_off])) < 1e-6
    # (5) and (9) are not exactly 0 for the true SDF: points near the surface have
    # small |f|. For uniform points in the box, the expected value is about the
    # shell volume area * 2 / gamma over the box volume 8.
    shell = 4 * math.pi * R ** 2 * 2 / 100 / 8
    assert sp_sdf.offsurface_loss(f_off, 100.0) == pytest.approx(shell, rel=0.3)
    # heat: 0.5 exp(-2 lambda |d|) (1 + 1) = exp(-2 lambda |d|), shell of width 1 / lambda
    assert sp_sdf.heat_loss(f_off, g_off, 15.0) == pytest.approx(4 * math.pi * R ** 2 * 2 / 30, rel=0.3)


def test_losses_grow_on_perturbed_fields(samples):
    on, normals, off = samples
    f_on, g_on = sphere(on, shift=0.1)  # surface moved by 0.1
    assert sp_sdf.surface_loss(f_on) == pytest.approx(0.1, abs=1e-6)
    _, g_flat = sphere(off, scale=0.5)  # |grad f| = 0.5 everywhere
    assert sp_sdf.eikonal_loss(g_flat) == pytest.approx(0.5, abs=1e-6)
    assert sp_sdf.eikonal_loss(g_flat, "square") == pytest.approx(0.25, abs=1e-6)  # the official code's
    steep = torch.tensor([[2.0, 0, 0], [0, 0.3, 0.4]])  # |grad f| 2 and 0.5: residuals 1 and -0.5
    assert sp_sdf.eikonal_loss(steep) == pytest.approx(0.75) and sp_sdf.eikonal_loss(steep, "square") == 0.625
    _, g_inward = sphere(on, scale=-1.0)  # normals flipped: 1 - cos = 2
    assert sp_sdf.normal_loss(g_inward, normals) == pytest.approx(2.0, abs=1e-6)
    f_off, g_off = sphere(off)
    f_low, g_low = sphere(off, scale=0.05)  # a field that stays near 0 in the whole box
    assert sp_sdf.offsurface_loss(f_low, 100.0) > 5 * sp_sdf.offsurface_loss(f_off, 100.0)
    assert sp_sdf.heat_loss(f_low, g_low, 15.0) > 5 * sp_sdf.heat_loss(f_off, g_off, 15.0)


def test_loss_terms_use_the_weights_and_the_split(samples):
    on, normals, off = samples
    x = torch.cat([on, off])
    f, g = sphere(x, shift=0.1)
    s = sp_sdf.Settings(loss="siren")  # weights 3e3, 1e2, 5, 1e2
    terms = sp_sdf.loss_terms(s, f, g, normals, len(on))
    assert set(terms) == {"surface", "normal", "eikonal", "offsurface"}
    assert terms["surface"] == pytest.approx(3e3 * 0.1, rel=1e-5)
    assert terms["normal"] == pytest.approx(0.0, abs=1e-3)
    expected_off = 1e2 * torch.exp(-100 * (off.norm(dim=1) - R + 0.1).abs()).mean()
    assert terms["offsurface"] == pytest.approx(expected_off.item(), rel=1e-5)
    h = sp_sdf.Settings(loss="hotspot")
    assert (h.w_surface, h.w_normal, h.w_eikonal, h.w_offsurface, h.w_heat) == (350, 0, 3, 0, 40)
    assert set(sp_sdf.loss_terms(h, f, g, None, len(on))) == {"surface", "eikonal", "heat"}
    assert sp_sdf.Settings(loss="hotspot", w_heat=30).w_heat == 30  # an explicit weight wins


def official_schedule(t, values):
    """HotSpot's piecewise-linear schedule as its config writes it, [v0, t1, v1, ..., v_end]:
    the value v_i at the fraction t_i of training (v0 at 0, v_end at 1), linear between."""
    knots = [(0.0, values[0])] + list(zip(values[1:-1:2], values[2:-1:2])) + [(1.0, values[-1])]
    for (t0, v0), (t1, v1) in zip(knots, knots[1:]):
        if t0 <= t <= t1:
            return v0 if t1 == t0 else v0 + (v1 - v0) * (t - t0) / (t1 - t0)


def test_hotspot_schedules_follow_the_official_config():
    s = sp_sdf.Settings(loss="hotspot", w_eikonal=1, w_heat=20, heat_lambda=3)
    official = dict(eikonal=[1, 0.2, 1, 10], heat=[20, 0.8, 20, 2], **{"lambda": [3, 0.2, 3, 30]})
    for t in (0.0, 0.1, 0.2, 0.35, 0.5, 0.8, 0.9, 0.99, 1.0):
        w = sp_sdf.loss_weights(t, s)
        for name, values in official.items():
            assert w[name] == pytest.approx(official_schedule(t, values), rel=1e-12), (name, t)
        assert (w["surface"], w["normal"], w["offsurface"]) == (350, 0, 0)
    assert sp_sdf.loss_weights(0.9, s)["heat"] == pytest.approx(11.0)  # by hand: 20 - 18 / 2
    siren = sp_sdf.Settings(loss="siren")  # no schedule: the weights of (6) throughout
    assert all(sp_sdf.loss_weights(t, siren)["eikonal"] == 5.0 for t in (0, 0.5, 0.99))


@pytest.mark.filterwarnings("ignore:Detected call of `lr_scheduler")  # the stand-in never steps
def test_training_follows_the_schedules(monkeypatch):
    """train() hands each step the weights of its own fraction of training."""
    seen = []
    def step(field, opt, points, normals, s, alpha, weights):
        seen.append(weights)
        return {"heat": 0.0}
    monkeypatch.setattr(sp_sdf, "training_step", step)
    s = sp_sdf.Settings(loss="hotspot", iters=10, levels=2, log2_table=8, hidden=8, device="cpu")
    cloud = sp_sdf.PointCloud(points=torch.rand(50, 3).numpy() - 0.5, normals=None, center=0, scale=1)
    sp_sdf.train(cloud, s, progress=False)
    assert [w["lambda"] for w in seen] == pytest.approx([official_schedule(k / 10, [3, 0.2, 3, 30]) for k in range(10)])
    assert seen[9]["heat"] == pytest.approx(official_schedule(0.9, [40, 0.8, 40, 4]))


def test_learning_rates_follow_a_half_cosine_over_the_last_share():
    """iters 8, decay over the last half to 0.1: steps 4-7 at t = 1/4, 1/2, 3/4, 1 of the half
    cosine, 0.1 + 0.9 (1 + cos(pi t)) / 2, written out by hand; both rates alike."""
    s = sp_sdf.Settings(iters=8, lr_decay=0.5, lr_floor=0.1, lr=2e-3, lr_table=4e-3, levels=2,
                        log2_table=8, hidden=8, batch=64, device="cpu")
    cloud = sp_sdf.PointCloud(points=torch.rand(50, 3).numpy() - 0.5,
                              normals=torch.nn.functional.normalize(torch.randn(50, 3), dim=1).numpy(),
                              center=0, scale=1)
    log = sp_sdf.train(cloud, s, progress=False)[1]
    half_cosine = [0.1 + 0.9 * (1 + c) / 2 for c in (math.sqrt(0.5), 0.0, -math.sqrt(0.5), -1.0)]
    assert [r["lr"] for r in log] == pytest.approx([2e-3 * f for f in [1, 1, 1, 1, *half_cosine]])
    assert [r["lr_table"] for r in log] == pytest.approx([4e-3 * f for f in [1, 1, 1, 1, *half_cosine]])
    assert [sp_sdf.lr_factor(k, dataclasses.replace(s, lr_decay=0.0)) for k in range(8)] == [1.0] * 8


@pytest.mark.parametrize("fast", [True, False])
@pytest.mark.parametrize("lr_decay, factor", [(0.0, 1.0), (1.0, 0.25)])
def test_adam_steps_at_the_scheduled_rate(lr_decay, factor, fast):
    """Adam's first step moves every parameter with a gradient by lr * sign(gradient): with one step
    that is the last of the decay, by lr_floor times each group's rate; on both paths."""
    s = sp_sdf.Settings(iters=1, lr_decay=lr_decay, lr_floor=0.25, lr=2e-3, lr_table=5e-3, levels=2,
                        log2_table=8, hidden=8, batch=64, device="cpu", noise="none", fast=fast)
    cloud = sp_sdf.PointCloud(points=torch.rand(50, 3).numpy() - 0.5,
                              normals=torch.nn.functional.normalize(torch.randn(50, 3), dim=1).numpy(),
                              center=0, scale=1)
    before = sp_sdf.make_field(s)
    with torch.no_grad():  # the encoding's input weights start at 0, which would leave the table still
        before.hidden[0].weight.normal_()
    field = sp_sdf.train(cloud, s, progress=False, field=copy.deepcopy(before))[0]
    for name, p in field.named_parameters():
        moved = (p - dict(before.named_parameters())[name]).abs()
        rate = s.lr_table if name.startswith("encoding.") else s.lr
        assert moved.max().item() == pytest.approx(factor * rate, rel=1e-3), name


@pytest.mark.parametrize("dim", [2, 3])
def test_importance_weights_give_the_box_mean(dim):
    """Half the points from a narrow Gaussian: the weighted mean of a function is its
    mean over the box (known in closed form), the plain mean is not."""
    torch.manual_seed(0)
    s = sp_sdf.Settings(loss="hotspot", off_gaussian=0.5, off_sigma=0.3)
    x, w = sp_sdf.offsurface_points(400_000, dim, s, "cpu")
    assert x.abs().max() <= 1
    assert (x.abs().amax(1) < 0.3).double().mean() > 2 * 0.3 ** dim  # crowded in the middle
    assert (w.mean()) == pytest.approx(1.0, rel=0.01)
    for g, box_mean in ((lambda x: x[:, 0] ** 2, 1 / 3),
                        (lambda x: x.pow(2).sum(1) ** 2, dim / 5 + dim * (dim - 1) / 9)):
        assert (g(x) * w).mean() == pytest.approx(box_mean, rel=0.01)
        assert abs(g(x).mean() - box_mean) > 0.1 * box_mean
    uniform = sp_sdf.Settings(loss="siren")
    assert sp_sdf.offsurface_points(10, dim, uniform, "cpu")[1] is None  # uniform: no weights
    # an odd batch: the weights follow the share actually drawn (round(2.5) = 2 of 5), not off_gaussian
    x, w = sp_sdf.offsurface_points(5, dim, s, "cpu")
    uniform, gauss = 2.0 ** -dim, torch.exp(-x.pow(2).sum(1) / (2 * 0.3 ** 2)) / (
        (2 * math.pi) ** (dim / 2) * 0.3 ** dim * math.erf(1 / (0.3 * math.sqrt(2))) ** dim)
    assert torch.allclose(w, uniform / (0.6 * uniform + 0.4 * gauss))


def test_heat_loss_on_a_sphere_sdf_matches_the_integral():
    """(9) on f = |x| - R, |grad f| = 1: the integral of exp(-2 lambda |r - R|) over the
    box, a radial one (numerical quadrature), from importance-weighted HotSpot samples."""
    from scipy.integrate import quad
    lam = 6.0
    want = quad(lambda r: 4 * math.pi * r * r * math.exp(-2 * lam * abs(r - R)), 0, 1, points=[R])[0]
    torch.manual_seed(1)
    x, w = sp_sdf.offsurface_points(400_000, 3, sp_sdf.Settings(loss="hotspot"), "cpu")
    f, g = sphere(x.double())
    assert sp_sdf.heat_loss(f, g, lam, w) == pytest.approx(want, rel=0.01)
    assert sp_sdf.heat_loss(f, 2 * g, lam, w) == pytest.approx(2.5 * want, rel=0.01)  # (|2|^2 + 1) / 2


def test_heat_weight_matches_the_official_estimator():
    """The official code sums loss / pdf over its samples and divides by their number,
    where a sample's pdf is its own component's density (uniform in [-1.1, 1.1]^3, or
    N(0, 0.354^2 I)) times the component's share: two estimates of the integral, added.
    Its weight 20 on that is our weight 40 on one estimate, on a sphere SDF's heat."""
    torch.manual_seed(2)
    lam, sigma, n = 6.0, 0.354, 200_000
    uniform = (torch.rand(n, 3) * 2 - 1) * 1.1
    gauss = torch.randn(n, 3) * sigma
    pdf = torch.cat([torch.full((n,), 0.5 / 2.2 ** 3),
                     0.5 * torch.exp(-gauss.pow(2).sum(1) / (2 * sigma ** 2)) / ((2 * math.pi) ** 1.5 * sigma ** 3)])
    f, g = sphere(torch.cat([uniform, gauss]).double())
    official = (0.5 * torch.exp(-2 * lam * f.abs()) * (g.pow(2).sum(1) + 1) / pdf).sum() / (2 * n)
    x, w = sp_sdf.offsurface_points(2 * n, 3, sp_sdf.Settings(loss="hotspot"), "cpu")
    ours = sp_sdf.heat_loss(*sphere(x.double()), lam, w)
    h = sp_sdf.Settings(loss="hotspot")
    assert h.w_heat * ours == pytest.approx(20 * official.item(), rel=0.02)


def settings(noise, **kw):
    return sp_sdf.Settings(noise=noise, iters=300, alpha=0.02, sp_frac=1 / 3, **kw)


def test_schedule_defaults_follow_the_schedule_and_options_win():
    assert (sp_sdf.Settings(noise="exp").alpha, sp_sdf.Settings(noise="exp").sp_frac) == (0.2, 0.5)
    assert (sp_sdf.Settings(noise="constant").alpha, sp_sdf.Settings(noise="constant").sp_frac) == (0.02, 1 / 3)
    assert (sp_sdf.Settings(noise="sine").alpha, sp_sdf.Settings(noise="sine").sp_frac) == (0.4, 0.5)
    assert sp_sdf.Settings(noise="sine", alpha=0.05, sp_frac=0.25).alpha == 0.05
    s = sp_sdf.Settings(noise="sine", iters=500)  # the report's T = 250 of 500 steps
    assert sp_sdf.sp_alpha(249, s) > 0 and sp_sdf.sp_alpha(250, s) == 0


def test_schedule_none_and_constant():
    assert all(sp_sdf.sp_alpha(t, settings("none")) == 0 for t in range(300))
    s = settings("constant")
    assert [sp_sdf.sp_alpha(t, s) for t in (0, 50, 99, 100, 299)] == [0.02, 0.02, 0.02, 0.0, 0.0]


def test_schedule_exp():
    s = settings("exp")  # SP phase: steps 0..99, alpha * 0.01^(t/100)
    assert sp_sdf.sp_alpha(0, s) == pytest.approx(0.02)
    assert sp_sdf.sp_alpha(50, s) == pytest.approx(0.002)  # 0.02 * sqrt(0.01)
    assert sp_sdf.sp_alpha(25, s) == pytest.approx(0.02 * 0.01 ** 0.25)
    assert sp_sdf.sp_alpha(99, s) == pytest.approx(0.02 * 0.01 ** 0.99)
    assert sp_sdf.sp_alpha(100, s) == 0.0 and sp_sdf.sp_alpha(250, s) == 0.0
    values = [sp_sdf.sp_alpha(t, s) for t in range(100)]
    assert all(a > b for a, b in zip(values, values[1:]))


def test_schedule_sine_is_the_reports_formula():
    # T = 100 steps, 5 oscillations, alpha_init 0.02, alpha_final 0.001
    s = settings("sine", sine_cycles=5, alpha_final=0.001)
    assert sp_sdf.sp_alpha(0, s) == pytest.approx(0.02)
    assert sp_sdf.sp_alpha(10, s) == pytest.approx(0.001)  # cos(pi) = -1: a trough
    assert sp_sdf.sp_alpha(20, s) == pytest.approx(0.001 + 0.019 * 0.8)  # a crest at t/T = 0.2
    assert sp_sdf.sp_alpha(5, s) == pytest.approx(0.001 + 0.019 * 0.95 * 0.5)  # cos(pi/2) = 0
    assert sp_sdf.sp_alpha(100, s) == 0.0


def test_reflection_keeps_noisy_points_in_the_box():
    def mirror(v):  # bounce off the walls one at a time
        while abs(v) > 1:
            v = 2 - v if v > 1 else -2 - v
        return v
    x = torch.tensor([0.3, 1.2, -1.3, 3.5, -2.5, 1.0, -1.0, 5.0, -7.3, 11.1])
    want = torch.tensor([mirror(v) for v in x.tolist()])
    assert torch.allclose(want[:5], torch.tensor([0.3, 0.8, -0.7, -0.5, 0.5]), atol=1e-6)
    assert torch.allclose(sp_sdf.reflect_into_box(x)[0], want, atol=1e-5)
    torch.manual_seed(0)
    pts = torch.rand(20000, 3) * 2 - 1
    noisy, _ = sp_sdf.reflect_into_box(pts + sp_sdf.sp_noise(pts, 0.5))  # std 0.95: many leave the box
    assert noisy.min() >= -1 and noisy.max() <= 1
    # the noise has the requested standard deviation where no reflection happened
    inner = (pts.abs() < 0.2).all(1)
    small = sp_sdf.reflect_into_box(pts[inner] + sp_sdf.sp_noise(pts[inner], 0.02))[0] - pts[inner]
    assert small.std().item() == pytest.approx(0.02 * 1.9, rel=0.05)


def test_reflection_slope_is_the_derivative_of_the_fold():
    x = torch.linspace(-7.9, 7.9, 2001, dtype=torch.float64)
    x = x[(torch.remainder(x + 1, 2) - 1).abs() < 0.99]  # away from the folds at odd integers
    y, slope = sp_sdf.reflect_into_box(x)
    eps = 1e-6
    fd = (sp_sdf.reflect_into_box(x + eps)[0] - sp_sdf.reflect_into_box(x - eps)[0]) / (2 * eps)
    assert torch.allclose(slope, fd, atol=1e-6)
    assert (slope == -1).any() and (slope == 1).any()


class RecordingOptimizer:
    """Stands in for Adam: keeps the gradient that the step hands it."""

    def __init__(self, field):
        self.params = list(field.parameters())

    def zero_grad(self, set_to_none=True):
        for p in self.params:
            p.grad = None

    def step(self):
        self.grads = [p.grad.clone() for p in self.params]


@pytest.mark.parametrize("loss,alpha", [("siren", 0.0), ("siren", 0.05), ("hotspot", 0.05),
                                        ("siren-heat", 0.05)])
def test_a_chunked_step_is_the_whole_batch_step(loss, alpha):
    """The batch's loss (6)/(10) and its gradient, against the same batch written out
    by hand in one piece: means over its surface, off-surface and all points, with
    autograd's gradient (clipped to length 1, as the step does)."""
    s = sp_sdf.Settings(loss=loss, levels=4, log2_table=10, base_res=4, finest_res=40, hidden=16,
                        batch=40, chunk=13)  # one of the 7 chunks straddles the surface/off-surface split
    torch.manual_seed(0)
    field = sp_sdf.make_field(s)
    with torch.no_grad():
        field.encoding.table.normal_()
    cloud = torch.nn.functional.normalize(torch.randn(100, 3), dim=1) * R
    normals = torch.nn.functional.normalize(cloud, dim=1)
    opt = RecordingOptimizer(field)
    torch.manual_seed(1)
    terms = sp_sdf.training_step(field, opt, cloud, normals, s, alpha)
    # the same random numbers, drawn in the step's order: batch, off-surface points, noise
    torch.manual_seed(1)
    pick = torch.randint(len(cloud), (s.batch,))
    off_points, importance = sp_sdf.offsurface_points(s.batch, 3, s, "cpu")  # (tested above)
    assert (importance is None) == (loss == "siren")
    x = torch.cat([cloud[pick], off_points])
    noise = alpha * sp_sdf.DIAGONAL * torch.randn_like(x)
    f, grad = field.sdf_and_grad(x, noise if alpha > 0 else None)
    on, off = slice(0, s.batch), slice(s.batch, None)
    want = dict(surface=s.w_surface * f[on].abs().mean(),
                normal=s.w_normal * (1 - torch.nn.functional.cosine_similarity(grad[on], normals[pick])).mean(),
                eikonal=s.w_eikonal * (grad.norm(dim=1) - 1).abs().mean(),
                offsurface=s.w_offsurface * torch.exp(-s.gamma * f[off].abs()).mean(),
                heat=s.w_heat * 8 * (0.5 * torch.exp(-2 * s.heat_lambda * f[off].abs())  # box volume 8
                                     * (grad[off].pow(2).sum(1) + 1) * importance).mean() if s.w_heat else 0)
    want = {k: v for k, v in want.items() if getattr(s, "w_" + k) > 0}
    assert set(terms) == set(want)
    for name in want:
        assert terms[name] == pytest.approx(want[name].item(), rel=1e-5)
    grads = torch.autograd.grad(sum(want.values()), opt.params)
    norm = torch.sqrt(sum(g.pow(2).sum() for g in grads))
    assert norm > 1  # so the step scales it to length 1
    for ours, g in zip(opt.grads, grads):
        assert torch.allclose(ours, g / norm, rtol=1e-4, atol=1e-6 * (g / norm).abs().max() + 1e-9)
    # and the same batch in one chunk gives the same again
    opt_whole = RecordingOptimizer(field)
    torch.manual_seed(1)
    whole = sp_sdf.training_step(field, opt_whole, cloud, normals,
                                 dataclasses.replace(s, chunk=2 * s.batch), alpha)
    assert whole == pytest.approx(terms, rel=1e-5)
    for a, b in zip(opt.grads, opt_whole.grads):
        assert torch.allclose(a, b, rtol=1e-4, atol=1e-6 * b.abs().max() + 1e-9)


def test_the_default_loss_is_sirens_with_the_heat_term_for_the_offsurface_term():
    """siren-heat: (6)'s surface, normal and eikonal terms as --loss siren has them, and in
    place of (5) the heat term (9) with HotSpot's lambda, schedules and sampling; its eikonal
    weight, 5 while SP lasts (the first half), then grows linearly to 50 at the end."""
    default, siren, hotspot = (sp_sdf.Settings(loss=name) for name in ("siren-heat", "siren", "hotspot"))
    assert sp_sdf.Settings().loss == "siren-heat"
    own = ("w_surface", "w_normal", "w_eikonal", "noise", "alpha")
    heat = ("w_heat", "heat_lambda", "heat_ramp", "heat_hold", "lambda_ramp", "lambda_hold", "off_gaussian")
    assert [getattr(default, k) for k in own] == [getattr(siren, k) for k in own]
    assert [getattr(default, k) for k in heat] == [getattr(hotspot, k) for k in heat]
    eikonal = [sp_sdf.loss_weights(t, default)["eikonal"] for t in (0.0, 0.5, 0.75, 1.0)]
    assert eikonal == pytest.approx([5, 5, 27.5, 50]) and default.sp_frac == 0.5
    assert {sp_sdf.loss_weights(t, siren)["eikonal"] for t in (0.0, 0.5, 1.0)} == {5.0}
    x = torch.randn(8, 3)
    terms = sp_sdf.loss_terms(default, x[:, 0], x, torch.nn.functional.normalize(x[:4], dim=1), 4)
    assert set(terms) == {"surface", "normal", "eikonal", "heat"}


def test_the_two_forms_of_the_normal_loss(samples):
    """(3) as written, 1 - grad f . n, sees the gradient's length; the cosine does not."""
    on, normals, _ = samples
    for scale, dot in ((1.0, 0.0), (2.0, -1.0), (0.5, 0.5), (-1.0, 2.0)):
        _, g = sphere(on, scale=scale)
        assert sp_sdf.normal_loss(g, normals, "dot") == pytest.approx(dot, abs=1e-6)
        assert sp_sdf.normal_loss(g, normals) == pytest.approx(0.0 if scale > 0 else 2.0, abs=1e-6)
    s = sp_sdf.Settings(loss="siren", normal_form="dot")
    f, g = sphere(on, scale=2.0)
    terms = sp_sdf.loss_terms(s, f, g, normals, len(on))
    assert terms["normal"].item() == pytest.approx(-s.w_normal, rel=1e-5)
