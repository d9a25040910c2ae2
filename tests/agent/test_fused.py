"""The fused LayerNorm + ReLU op (roboaux::ln_relu): autograd's gradients, NaN, the fallback."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import torch
from torch import Tensor

from roboaux_lab.agent import fused, kernels
from roboaux_lab.stacked import LN_EPS, block, dense_block, fused_blocks


@pytest.fixture
def lib(monkeypatch: pytest.MonkeyPatch) -> Iterator[object]:
    monkeypatch.setenv(kernels.ENV_SWITCH, "c")
    kernels.reset()
    loaded = kernels.library()
    if loaded is None:
        pytest.skip("no C compiler: the kernels cannot be built here")
    yield loaded
    kernels.reset()


def leaves(n: int, b: int, d: int, seed: int = 0) -> tuple[Tensor, Tensor, Tensor]:
    """h, and gamma and beta as (N, 1, D) leaf views into a wider flat buffer (the banks' layout)."""
    g = torch.Generator().manual_seed(seed)
    buf = torch.randn(n, 3 * d + 5, generator=g)
    gamma = buf[:, 3 : 3 + d].view(n, 1, d).requires_grad_()
    beta = buf[:, 2 * d + 4 : 3 * d + 4].view(n, 1, d).requires_grad_()
    return torch.randn(n, b, d, generator=g).requires_grad_(), gamma, beta


def reference(h: Tensor, gamma: Tensor, beta: Tensor) -> Tensor:
    return torch.relu(torch.addcmul(beta, torch.nn.functional.layer_norm(h, h.shape[-1:], eps=LN_EPS), gamma))


@pytest.mark.parametrize("d", [64, 13])  # 13: the scalar tail of every row loop
def test_the_op_and_its_autograd_formula_equal_the_torch_ops(lib: object, d: int) -> None:
    h, gamma, beta = leaves(3, 10, d)
    gy = torch.randn(3, 10, d)
    out = fused.ln_relu(h, gamma, beta)
    ref = reference(h, gamma, beta)
    torch.testing.assert_close(out, ref, rtol=1e-5, atol=1e-6)
    mine = torch.autograd.grad((out * gy).sum(), [h, gamma, beta])
    theirs = torch.autograd.grad((ref * gy).sum(), [h, gamma, beta])
    for m, t in zip(mine, theirs, strict=True):
        assert torch.count_nonzero(t) > 0
        torch.testing.assert_close(m, t, rtol=1e-5, atol=1e-5)


def test_only_the_input_gradient_when_gamma_and_beta_are_frozen(lib: object) -> None:
    h, gamma, beta = leaves(2, 6, 16)
    gy = torch.randn(2, 6, 16)
    (dh,) = torch.autograd.grad((fused.ln_relu(h, gamma.detach(), beta.detach()) * gy).sum(), [h])
    (ref,) = torch.autograd.grad((reference(h, gamma, beta) * gy).sum(), [h])
    torch.testing.assert_close(dh, ref, rtol=1e-5, atol=1e-5)


def test_opcheck_passes_on_both_ops(lib: object) -> None:
    h, gamma, beta = leaves(2, 5, 8)
    torch.library.opcheck(torch.ops.roboaux.ln_relu.default, (h, gamma, beta, LN_EPS))
    with torch.no_grad():
        out, mean, rstd = torch.ops.roboaux.ln_relu(h, gamma, beta, LN_EPS)
    gy = torch.randn(2, 5, 8)
    for params in (True, False):
        args = (gy, out, h.detach(), mean, rstd, gamma.detach(), params)
        torch.library.opcheck(torch.ops.roboaux.ln_relu_backward.default, args)


def test_nan_propagates_as_through_the_torch_ops(lib: object) -> None:
    h, gamma, beta = leaves(2, 4, 16)
    with torch.no_grad():
        h[1, 2, 5] = float("nan")
    out = fused.ln_relu(h, gamma, beta)
    assert torch.equal(out.isnan(), reference(h, gamma, beta).isnan())
    assert out[1, 2].isnan().all() and not out[0].isnan().any()  # the row, and only that member's
    (dgamma,) = torch.autograd.grad(out.sum(), [gamma])
    assert dgamma[1].isnan().any() and not dgamma[0].isnan().any()


def test_what_the_kernels_cannot_read_takes_the_torch_ops(lib: object) -> None:
    h, gamma, beta = leaves(2, 4, 8)
    h64, g64, b64 = (t.detach().double() for t in (h, gamma, beta))
    assert torch.equal(fused.ln_relu(h64, g64, b64), reference(h64, g64, b64))  # float64
    shared = gamma.detach()[:1]  # one gamma for two members
    assert not fused.fits(h, shared)
    assert torch.equal(fused.ln_relu(h, shared, beta), reference(h, shared, beta))


def test_block_runs_the_fused_op_only_inside_the_context(lib: object) -> None:
    gens = [torch.Generator().manual_seed(s) for s in range(2)]
    p: dict[str, Tensor] = {}
    dense_block(p, "l", 7, 6, gens, layer_norm=True)
    x = torch.randn(2, 9, 7)
    calls: list[int] = []

    def spy(h: Tensor, g: Tensor, b: Tensor) -> Tensor:
        calls.append(1)
        return fused.ln_relu(h, g, b)

    plain = block(p, "l", x)
    with fused_blocks(spy):
        inside = block(p, "l", x)
        with fused_blocks(None):
            assert torch.equal(block(p, "l", x), plain)  # None: the torch ops
    assert calls == [1]
    assert torch.equal(block(p, "l", x), plain)  # the context is gone
    torch.testing.assert_close(inside, plain, rtol=1e-5, atol=1e-6)
