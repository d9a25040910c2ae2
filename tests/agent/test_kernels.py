"""The fused C kernels equal the torch ops they replace, member by member, and fall back cleanly."""

from __future__ import annotations

import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch
from torch import Tensor

from roboaux_lab.agent import kernels
from roboaux_lab.stacked import LN_EPS


@pytest.fixture
def lib(monkeypatch: pytest.MonkeyPatch) -> Iterator[object]:
    monkeypatch.setenv(kernels.ENV_SWITCH, "c")
    kernels.reset()
    loaded = kernels.library()
    if loaded is None:
        pytest.skip("no C compiler: the kernels cannot be built here")
    yield loaded
    kernels.reset()


def params(n: int, d: int, seed: int = 0) -> tuple[Tensor, Tensor]:
    """gamma and beta as (N, 1, D) views into a wider flat buffer, like the parameter banks."""
    g = torch.Generator().manual_seed(seed)
    buf = torch.randn(n, 3 * d + 5, generator=g)
    return buf[:, 3 : 3 + d].view(n, 1, d), buf[:, 2 * d + 4 : 3 * d + 4].view(n, 1, d)


def reference(h: Tensor, gamma: Tensor, beta: Tensor) -> Tensor:
    return torch.relu(torch.nn.functional.layer_norm(h, h.shape[-1:], eps=LN_EPS) * gamma + beta)


@pytest.mark.parametrize("d", [64, 13])  # 13: the scalar tail of every row loop
def test_forward_equals_layer_norm_affine_relu(lib: object, d: int) -> None:
    gamma, beta = params(3, d)
    h = torch.randn(3, 9, d) * 2 + 0.5
    out, mean, rstd = kernels.ln_relu_fwd(lib, h, gamma, beta, LN_EPS)  # type: ignore[arg-type]
    torch.testing.assert_close(out, reference(h, gamma, beta), rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(mean, h.mean(-1))
    torch.testing.assert_close(rstd, 1 / torch.sqrt(h.var(-1, unbiased=False) + LN_EPS))
    assert (out == 0).any() and (out > 0).any()  # both sides of the ReLU were exercised


@pytest.mark.parametrize("rows", [None, 4])
@pytest.mark.parametrize("d", [64, 13])
def test_backward_equals_autograd(lib: object, rows: int | None, d: int) -> None:
    gamma, beta = params(2, d, seed=1)
    gamma, beta = gamma.clone().requires_grad_(), beta.clone().requires_grad_()
    h = (torch.randn(2, 7, d) * 2).requires_grad_()
    gy = torch.randn(2, 7, d)
    out = reference(h, gamma, beta)
    used = 7 if rows is None else rows
    # rows: gamma, beta and the bias see only the first rows; dL/dh is wanted for all of them
    grad_h = torch.autograd.grad((out * gy).sum(), h, retain_graph=True)[0]
    g_gamma, g_beta = torch.autograd.grad((out[:, :used] * gy[:, :used]).sum(), [gamma, beta])
    with torch.no_grad():
        out_c, mean, rstd = kernels.ln_relu_fwd(lib, h, gamma, beta, LN_EPS)  # type: ignore[arg-type]
        dh, pg = kernels.ln_relu_bwd(lib, gy, out_c, h, mean, rstd, gamma, rows, True)  # type: ignore[arg-type]
        dh_only, none = kernels.ln_relu_bwd(lib, gy, out_c, h, mean, rstd, gamma, rows, False)  # type: ignore[arg-type]
    assert pg is not None and none is None
    tol = {"rtol": 1e-4, "atol": 1e-5}
    torch.testing.assert_close(dh, grad_h, **tol)
    assert torch.equal(dh_only, dh)
    torch.testing.assert_close(pg[0], g_gamma, **tol)
    torch.testing.assert_close(pg[1], g_beta, **tol)
    torch.testing.assert_close(pg[2], grad_h[:, :used].sum(1, keepdim=True), **tol)  # the bias: sum of dh


def test_a_member_gets_the_same_bits_in_any_stack(lib: object) -> None:
    gamma, beta = params(3, 64, seed=2)
    h, gy = torch.randn(3, 11, 64), torch.randn(3, 11, 64)
    out, mean, rstd = kernels.ln_relu_fwd(lib, h, gamma, beta, LN_EPS)  # type: ignore[arg-type]
    dh, pg = kernels.ln_relu_bwd(lib, gy, out, h, mean, rstd, gamma, 5, True)  # type: ignore[arg-type]
    sl = slice(1, 2)
    out1, mean1, rstd1 = kernels.ln_relu_fwd(lib, h[sl].clone(), gamma[sl], beta[sl], LN_EPS)  # type: ignore[arg-type]
    dh1, pg1 = kernels.ln_relu_bwd(lib, gy[sl].clone(), out1, h[sl].clone(), mean1, rstd1, gamma[sl], 5, True)  # type: ignore[arg-type]
    assert pg is not None and pg1 is not None
    for a, b in [(out[sl], out1), (dh[sl], dh1), *((x[sl], y) for x, y in zip(pg, pg1, strict=True))]:
        assert torch.equal(a, b)


def test_nan_propagates_as_through_torch(lib: object) -> None:
    gamma, beta = params(1, 64)
    h = torch.randn(1, 3, 64)
    h[0, 1, 5] = float("nan")
    out, _, _ = kernels.ln_relu_fwd(lib, h, gamma, beta, LN_EPS)  # type: ignore[arg-type]
    assert torch.isnan(out[0, 1]).all() and torch.isfinite(out[0, [0, 2]]).all()
    assert torch.equal(torch.isnan(out), torch.isnan(reference(h, gamma, beta)))


def test_layouts_the_kernels_cannot_read_are_refused(lib: object) -> None:
    gamma, beta = params(2, 8)
    with pytest.raises(ValueError, match="contiguous float32"):
        kernels.ln_relu_fwd(lib, torch.randn(2, 8, 5).transpose(1, 2), gamma, beta, LN_EPS)  # type: ignore[arg-type]
    out, mean, rstd = kernels.ln_relu_fwd(lib, torch.randn(2, 5, 8), gamma, beta, LN_EPS)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="do not match"):  # a wrong gy would read past its end
        kernels.ln_relu_bwd(lib, torch.randn(2, 4, 8), out, out, mean, rstd, gamma, None, True)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="rows=6 outside"):
        kernels.ln_relu_bwd(lib, out, out, out, mean, rstd, gamma, 6, True)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"shape \(1, 1, 8\)"):  # fewer members than h
        kernels.ln_relu_fwd(lib, torch.randn(2, 5, 8), gamma[:1], beta[:1], LN_EPS)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="stride 1"):
        kernels.ln_relu_fwd(lib, torch.randn(2, 5, 8), gamma, torch.randn(2, 1, 16)[..., ::2], LN_EPS)  # type: ignore[arg-type]


def test_the_switch_selects_the_torch_path(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(kernels.ENV_SWITCH, "torch")
    kernels.reset()
    try:
        assert kernels.library() is None
    finally:
        kernels.reset()


def test_no_compiler_warns_once_and_falls_back(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv(kernels.ENV_SWITCH, "c")
    monkeypatch.setenv("ROBOAUX_KERNEL_CACHE", str(tmp_path))  # nothing built here yet
    monkeypatch.setenv("CC", "false")  # a "compiler" that always fails
    kernels.reset()
    try:
        with pytest.warns(RuntimeWarning, match="C kernels unavailable"):
            assert kernels.library() is None
        assert kernels.library() is None  # remembered: no second build, no second warning
        assert kernels.unavailable() == (
            "C kernels unavailable (false failed with exit status 1); "
            "training uses torch ops, epochs about 20% longer"
        )
        assert list(tmp_path.iterdir()) == []  # no half-written library left behind
    finally:
        kernels.reset()


def test_a_built_library_is_reused(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    if kernels.shutil.which("cc") is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv("ROBOAUX_KERNEL_CACHE", str(tmp_path))
    first = kernels._build("cc")
    assert first.exists() and first.parent == tmp_path

    def no_compiler(*args: object, **kwargs: object) -> None:
        raise AssertionError("rebuilt")

    monkeypatch.setattr(subprocess, "run", no_compiler)
    assert kernels._build("cc") == first


def test_parameter_gradients_land_in_flat_views_with_the_same_bits(lib: object) -> None:
    gamma, beta = params(3, 64, seed=4)
    h, gy = torch.randn(3, 9, 64), torch.randn(3, 9, 64)
    out, mean, rstd = kernels.ln_relu_fwd(lib, h, gamma, beta, LN_EPS)  # type: ignore[arg-type]
    dh, pg = kernels.ln_relu_bwd(lib, gy, out, h, mean, rstd, gamma, 7, True)  # type: ignore[arg-type]
    flat = torch.full((3, 3 * 64 + 16), float("nan"))  # a gradient buffer: padding after the three
    dest = tuple(flat[:, i * 64 : (i + 1) * 64].view(3, 1, 64) for i in range(3))
    dh2, pg2 = kernels.ln_relu_bwd(lib, gy, out, h, mean, rstd, gamma, 7, True, dest)  # type: ignore[arg-type]
    assert pg is not None and pg2 is not None and torch.equal(dh, dh2)
    for a, b, d in zip(pg, pg2, dest, strict=True):
        assert torch.equal(a, b) and b.data_ptr() == d.data_ptr()
    assert torch.isnan(flat[:, 3 * 64 :]).all()  # nothing written past the views
    with pytest.raises(ValueError, match="one member stride"):
        kernels.ln_relu_bwd(lib, gy, out, h, mean, rstd, gamma, 7, True, (dest[0], dest[1], pg[2]))  # type: ignore[arg-type]


@pytest.mark.parametrize("width", [26752, 19])  # Humanoid's critic representation; a scalar tail
def test_l2_grad_is_addcmul_of_the_scaled_coefficients(lib: object, width: int) -> None:
    bank = torch.randn(3, 2 * width + 16)
    f = bank[:, 16 : 16 + width]  # a bank's rows: member stride != width
    g, coef, scale = torch.randn(3, width) * 1e-3, torch.zeros(width), torch.rand(3) * 7
    coef[: width // 2] = 0.005
    want = torch.addcmul(g, f, coef * scale.unsqueeze(-1))
    got = kernels.l2_grad(lib, g, f, coef, scale)  # type: ignore[arg-type]
    if torch.backends.cpu.get_cpu_capability() in ("AVX2", "AVX512"):  # torch's addcmul: one FMA
        assert torch.equal(got, want)
    else:
        torch.testing.assert_close(got, want)
    with pytest.raises(ValueError, match="scale"):
        kernels.l2_grad(lib, g, f, coef, scale[:2])  # type: ignore[arg-type]


def test_the_wrappers_refuse_what_the_c_loops_cannot_read(lib: object) -> None:
    h = torch.randn(2, 4, 8)
    gamma, beta = params(2, 8)
    with pytest.raises(ValueError, match="contiguous float32"):
        kernels.ln_relu_fwd(lib, h.transpose(1, 2).contiguous().transpose(1, 2), gamma, beta, LN_EPS)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="contiguous float32"):
        kernels.ln_relu_fwd(lib, h.double(), gamma, beta, LN_EPS)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="shape"):
        kernels.ln_relu_fwd(lib, h, gamma[:1], beta, LN_EPS)  # type: ignore[arg-type]


def _lane_sum(x: Tensor) -> Tensor:
    """Row sums as the kernels add: 16 accumulators over the full chunks of 16, reduced as
    (a[j] + a[j + 8]), then (s[j] + s[j + 4]), then (s[0] + s[2]) + (s[1] + s[3]); the tail after."""
    *lead, d = x.shape
    acc, full = torch.zeros(*lead, 16), d - d % 16
    for i in range(0, full, 16):
        acc = acc + x[..., i : i + 16]
    s8 = acc[..., :8] + acc[..., 8:]
    s4 = s8[..., :4] + s8[..., 4:]
    s = (s4[..., 0] + s4[..., 2]) + (s4[..., 1] + s4[..., 3])
    for i in range(full, d):
        s = s + x[..., i]
    return s


@pytest.mark.parametrize("d", [64, 100, 17, 8])
def test_the_mean_sums_in_the_fixed_lane_order(lib: object, d: int) -> None:
    g = torch.Generator().manual_seed(d)
    h = torch.randn(3, 10, d, generator=g) * torch.logspace(-3, 3, d)[torch.randperm(d, generator=g)]
    gamma, beta = params(3, d)
    _, mean, _ = kernels.ln_relu_fwd(lib, h, gamma, beta, LN_EPS)  # type: ignore[arg-type]
    want = _lane_sum(h) / d  # adds and one division: no rounding the compiler may choose
    assert torch.equal(mean.view(torch.int32), want.view(torch.int32))
    in_order = torch.zeros(3, 10)
    for i in range(d):
        in_order = in_order + h[..., i]
    assert d < 16 or not torch.equal(in_order / d, want)  # the order shows in these bits


@pytest.mark.parametrize("d", [64, 40, 18])  # 40, 18: the general loops, tails of 8 and 2
def test_exact_inputs_give_the_hand_checked_bits(lib: object, d: int) -> None:
    """Rows mu + c, c = +-32 as many of each: mean mu, variance 1024 (+ eps rounds away), rstd
    1 / 32 and xhat = +-1 exactly; gamma powers of two, beta and gy multiples of 1/8. So every
    product below is exact, every row sum too, and each other add, division and sqrt rounds
    once, fused or not: the bits follow from the formulas, written here in float32 torch ops."""
    n, b, rows = 2, 6, 4
    g = torch.Generator().manual_seed(7)
    sign = torch.where(torch.rand(n, b, d, generator=g).argsort(-1) < d // 2, 1.0, -1.0)
    mu = torch.randint(-8, 9, (n, b, 1), generator=g).float() / 4
    h = mu + 32 * sign
    gamma = 2.0 ** torch.randint(-2, 3, (n, 1, d), generator=g).float()
    beta = torch.randint(-16, 17, (n, 1, d), generator=g).float() / 8
    gy = torch.randint(-16, 17, (n, b, d), generator=g).float() / 8
    out, mean, rstd = kernels.ln_relu_fwd(lib, h, gamma, beta, LN_EPS)  # type: ignore[arg-type]
    dh, pg = kernels.ln_relu_bwd(lib, gy, out, h, mean, rstd, gamma, rows, True)  # type: ignore[arg-type]
    assert pg is not None
    want_rstd = 1 / torch.sqrt(torch.full((n, b), 1024.0) + torch.tensor(LN_EPS))
    assert torch.equal(want_rstd, torch.full((n, b), 1 / 32))
    xhat = sign * 32 * want_rstd[..., None]
    want_out = torch.relu(xhat * gamma + beta)  # xhat * gamma exact: one rounding either way
    gh = torch.where(want_out > 0, gy, torch.zeros(()))
    m1, m2 = (gh * gamma).sum(-1) / d, (gh * gamma * xhat).sum(-1) / d  # exact sums
    want_dh = want_rstd[..., None] * (gh * gamma - m1[..., None] - xhat * m2[..., None])
    sums = [torch.zeros(n, 1, d) for _ in range(3)]
    for r in range(rows):  # row after row, as the kernels add them
        sums = [s + t[:, r : r + 1] for s, t in zip(sums, (gh * xhat, gh, want_dh), strict=True)]
    assert torch.equal(mean, mu.squeeze(-1)) and (out == 0).any() and (out > 0).any()
    for got, want in zip((rstd, out, dh, *pg), (want_rstd, want_out, want_dh, *sums), strict=True):
        assert torch.equal(got.view(torch.int32), want.contiguous().view(torch.int32))
