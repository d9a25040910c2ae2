"""Each registered aux loss through its module interface: __call__(AuxBatch, lam) on (S, B, D).

GOLDEN holds one hand-computed case per registered loss; test_registry checks that every
registered name has one, so a new loss cannot land without it. Notation as in
test_functional: m(x) = mean_i x_i^2, sim(x) = exp(-10 m(x)).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest
import torch
from torch import Tensor
from torch.testing import assert_close

from roboaux_lab.losses import AUX_LOSSES, AuxBatch, HeadShape

F64 = torch.float64
E = math.exp
LAM = 10.0
Z_FIELDS = ("z1", "zk", "zk1")


def t(x: object) -> Tensor:
    return torch.tensor(x, dtype=F64)


def _batch(z0: Tensor, **kw: Tensor | None) -> AuxBatch:
    """An AuxBatch with zeros / None wherever a case does not care."""
    s, b = z0.shape[:2]
    zeros_a = torch.zeros(s, b, 1, dtype=F64)
    fields: dict[str, Tensor | None] = {
        "z0": z0,
        "z1": None,
        "zk": None,
        "zk1": None,
        "a": zeros_a,
        "ak": zeros_a.clone(),
        "r": torch.zeros(s, b, dtype=F64),
        "rk": torch.zeros(s, b, dtype=F64),
        "mask": None,
        "obs1": torch.zeros(s, b, 1, dtype=F64),
        "head": None,
    }
    fields.update(kw)
    return AuxBatch(**fields)  # type: ignore[arg-type]


def tc_case() -> AuxBatch:
    # S = 2, B = 1, D = 2, A = 1
    # member 0: dz = [1, 1] (m = 1), a = 0 (m = 0)    => e^{-10}*0 + e^0*1 = 1
    # member 1: dz = 0 (m = 0), a = [0.5] (m = 0.25)   => e^0*0.25 + e^{-2.5}*0 = 0.25
    z0 = torch.zeros(2, 1, 2, dtype=F64)
    z1 = t([[[1.0, 1.0]], [[0.0, 0.0]]])
    a = t([[[0.0]], [[0.5]]])
    return _batch(z0, z1=z1, a=a)


def prop_case() -> AuxBatch:
    # S = 1, B = 2, D = 1, z0 = 0
    # pair 0: dz_j = 1 (m 1), dz_k = 2 (m 4), a_j = a_k = 0.5 (diff 0, sim 1) => (4-1)^2 = 9
    # pair 1: dz_j = 1, dz_k = -1: equal magnitudes                         => 0
    # mean = 4.5
    z0 = torch.zeros(1, 2, 1, dtype=F64)
    return _batch(
        z0,
        z1=t([[[1.0], [1.0]]]),
        zk=z0.clone(),
        zk1=t([[[2.0], [-1.0]]]),
        a=t([[[0.5], [0.0]]]),
        ak=t([[[0.5], [0.0]]]),
    )


def caus_case() -> AuxBatch:
    # S = 2, B = 2, D = 1, equal actions (sim 1)
    # member 0: pair 0: z_k = z_j (sim 1), r_k - r_j = 1 => 1; pair 1: z_k - z_j = 1 (sim e^{-10}),
    #           r_k - r_j = 1 => e^{-10}; mean (1 + e^{-10}) / 2
    # member 1: pair 0: r diff 2 => 4; pair 1: r diff 0 => 0; mean 2
    z0 = torch.zeros(2, 2, 1, dtype=F64)
    zk = t([[[0.0], [1.0]], [[0.0], [0.0]]])
    r = torch.zeros(2, 2, dtype=F64)
    rk = t([[1.0, 1.0], [2.0, 0.0]])
    return _batch(z0, zk=zk, r=r, rk=rk)


def repeat_case() -> AuxBatch:
    # S = 1, B = 2, D = 1, z0 = z_k = 0 (sim 1), equal actions (sim 1)
    # pair 0: dz_j = 1, dz_k = 0 => m(-1) = 1; pair 1: dz_j = dz_k = 1 => m(0) = 0; mean 0.5
    z0 = torch.zeros(1, 2, 1, dtype=F64)
    return _batch(z0, z1=t([[[1.0], [1.0]]]), zk=z0.clone(), zk1=t([[[0.0], [1.0]]]))


def predict_head(
    layer_norm: bool = True, z_dim: int = 1, act_dim: int = 1, obs_dim: int = 2, width: int = 4
) -> dict[str, Tensor]:
    head = AUX_LOSSES.get("predict")().init_head(
        HeadShape(z_dim=z_dim, act_dim=act_dim, obs_dim=obs_dim, width=width, layer_norm=layer_norm),
        [torch.Generator().manual_seed(0)],
    )
    assert head is not None
    return {k: torch.zeros_like(v, dtype=F64) for k, v in head.items()}


def predict_case() -> AuxBatch:
    # every weight zero => hidden = relu(LN(0) * 0 + 0) = 0, prediction = out.b = [1, -1]
    # target rows [1, -1], [3, 1]: diffs [0, 0], [2, 2] => 1/2 (0 + 0 + 4 + 4) = 4
    head = predict_head()
    head["pred.out.b"] = t([[[1.0, -1.0]]])
    z0 = t([[[0.7], [-0.2]]])  # (S=1, B=2, z_dim=1); irrelevant with zero weights
    return _batch(z0, obs1=t([[[1.0, -1.0], [3.0, 1.0]]]), head=head)


GOLDEN: dict[str, tuple[Callable[[], AuxBatch], Tensor]] = {
    "tc": (tc_case, t([1.0, 0.25])),
    "prop": (prop_case, t([4.5])),
    "caus": (caus_case, t([(1 + E(-10.0)) / 2, 2.0])),
    "repeat": (repeat_case, t([0.5])),
    "predict": (predict_case, t([4.0])),
}


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_golden_value(name: str) -> None:
    build, expected = GOLDEN[name]
    out = AUX_LOSSES.get(name)()(build(), LAM)
    assert out.shape == expected.shape
    assert_close(out, expected)


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_undeclared_inputs_may_be_none(name: str) -> None:
    loss = AUX_LOSSES.get(name)()
    build, expected = GOLDEN[name]
    x = build()
    unused = {f: None for f in Z_FIELDS if f not in loss.needs}
    assert_close(loss(x._replace(**unused), LAM), expected)


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_undeclared_inputs_are_ignored(name: str) -> None:
    # filling an undeclared z with garbage changes nothing
    loss = AUX_LOSSES.get(name)()
    build, expected = GOLDEN[name]
    x = build()
    junk = {f: torch.full_like(x.z0, 123.0) for f in Z_FIELDS if f not in loss.needs}
    assert_close(loss(x._replace(**junk), LAM), expected)


DECLARED = [(n, f) for n in sorted(GOLDEN) for f in sorted(AUX_LOSSES.get(n).needs)]


@pytest.mark.parametrize(("name", "field"), DECLARED)
def test_declared_inputs_are_used(name: str, field: str) -> None:
    loss = AUX_LOSSES.get(name)()
    build, expected = GOLDEN[name]
    x = build()
    shifted = x._replace(**{field: getattr(x, field) + 0.5})
    assert not torch.allclose(loss(shifted, LAM), expected)


def test_needs_declarations() -> None:
    needs = {n: AUX_LOSSES.get(n).needs for n in AUX_LOSSES.names()}
    assert needs == {
        "tc": {"z1"},
        "prop": {"z1", "zk", "zk1"},
        "caus": {"zk"},
        "repeat": {"z1", "zk", "zk1"},
        "predict": frozenset(),
    }
    for n, ns in needs.items():
        assert ns <= set(Z_FIELDS), n


def test_caus_changing_zk_changes_value() -> None:
    # caus_case member 0 pair 0: z_k 0 -> 0.5 gives sim e^{-10*0.25}: (e^{-2.5} + e^{-10}) / 2
    x = caus_case()
    zk = x.zk.clone()  # type: ignore[union-attr]
    zk[0, 0, 0] = 0.5
    out = AUX_LOSSES.get("caus")()(x._replace(zk=zk), LAM)
    assert_close(out, t([(E(-2.5) + E(-10.0)) / 2, 2.0]))


def test_lam_reaches_the_module() -> None:
    # caus_case member 0 with lam = 1: (1 + e^{-1}) / 2; member 1 has only sim(0) pairs: 2
    assert_close(AUX_LOSSES.get("caus")()(caus_case(), 1.0), t([(1 + E(-1.0)) / 2, 2.0]))
    # tc with both terms non-zero: m(dz) = 1, m(a) = 0.25 => e^{-lam}*0.25 + e^{-lam/4}*1
    x = _batch(torch.zeros(1, 1, 2, dtype=F64), z1=t([[[1.0, 1.0]]]), a=t([[[0.5]]]))
    tc = AUX_LOSSES.get("tc")()
    assert_close(tc(x, 10.0), t([0.25 * E(-10.0) + E(-2.5)]))
    assert_close(tc(x, 1.0), t([0.25 * E(-1.0) + E(-0.25)]))


@pytest.mark.parametrize("name", ["prop", "caus", "repeat"])
def test_mask_reaches_the_module(name: str) -> None:
    build, expected = GOLDEN[name]
    x = build()
    loss = AUX_LOSSES.get(name)()
    s, b = x.z0.shape[:2]
    all_valid = loss(x._replace(mask=torch.ones(s, b, dtype=torch.bool)), LAM)
    assert_close(all_valid, expected)
    none_valid = loss(x._replace(mask=torch.zeros(s, b, dtype=torch.bool)), LAM)
    assert_close(none_valid, torch.zeros(s, dtype=F64))


def test_mask_selects_pairs_in_module() -> None:
    # prop_case with only pair 0 valid: 9; repeat_case with only pair 0: 1
    m = torch.tensor([[True, False]])
    assert_close(AUX_LOSSES.get("prop")()(prop_case()._replace(mask=m), LAM), t([9.0]))
    assert_close(AUX_LOSSES.get("repeat")()(repeat_case()._replace(mask=m), LAM), t([1.0]))


# --- predict's head ---------------------------------------------------------------------------


def test_predict_head_shapes() -> None:
    shape = HeadShape(z_dim=3, act_dim=2, obs_dim=5, width=4, layer_norm=True)
    gens = [torch.Generator().manual_seed(0), torch.Generator().manual_seed(1)]
    head = AUX_LOSSES.get("predict")().init_head(shape, gens)
    assert head is not None
    assert {k: tuple(v.shape) for k, v in head.items()} == {
        # vectors are (S, 1, n): they broadcast over the batch without an unsqueeze
        "pred.h.w": (2, 5, 4),
        "pred.h.b": (2, 1, 4),
        "pred.h.ln_g": (2, 1, 4),
        "pred.h.ln_b": (2, 1, 4),
        "pred.out.w": (2, 4, 5),
        "pred.out.b": (2, 1, 5),
    }
    # one draw per member from its own generator
    assert not torch.equal(head["pred.h.w"][0], head["pred.h.w"][1])
    no_ln = AUX_LOSSES.get("predict")().init_head(shape._replace(layer_norm=False), gens)
    assert no_ln is not None and "pred.h.ln_g" not in no_ln


def test_predict_head_is_seeded() -> None:
    shape = HeadShape(z_dim=2, act_dim=1, obs_dim=2, width=4, layer_norm=True)
    h1 = AUX_LOSSES.get("predict")().init_head(shape, [torch.Generator().manual_seed(0)])
    h2 = AUX_LOSSES.get("predict")().init_head(shape, [torch.Generator().manual_seed(0)])
    h3 = AUX_LOSSES.get("predict")().init_head(shape, [torch.Generator().manual_seed(1)])
    assert h1 is not None and h2 is not None and h3 is not None
    assert all(torch.equal(h1[k], h2[k]) for k in h1)
    assert not torch.equal(h1["pred.h.w"], h3["pred.h.w"])


def test_predict_through_hidden_layer() -> None:
    # no LN, z_dim = a_dim = 1, width 2, obs_dim 1: hidden W = I so h = relu([z, a]),
    # out.w = [[1], [1]] so prediction = relu(z) + relu(a)
    head = predict_head(layer_norm=False, obs_dim=1, width=2)
    head["pred.h.w"] = t([[[1.0, 0.0], [0.0, 1.0]]])
    head["pred.out.w"] = t([[[1.0], [1.0]]])
    z0 = t([[[2.0], [-1.0]]])
    a = t([[[1.0], [0.5]]])
    # predictions: 2 + 1 = 3, 0 + 0.5 = 0.5; targets 0, 0.5 => 1/2 (9 + 0) = 4.5
    x = _batch(z0, a=a, obs1=t([[[0.0], [0.5]]]), head=head)
    assert_close(AUX_LOSSES.get("predict")()(x, LAM), t([4.5]))
    # lam plays no role in predict
    assert_close(AUX_LOSSES.get("predict")()(x, 1.0), t([4.5]))


def test_predict_uses_its_head_and_target() -> None:
    x = predict_case()
    loss = AUX_LOSSES.get("predict")()
    head = dict(x.head)  # type: ignore[arg-type]
    head["pred.out.b"] = t([[[0.0, 0.0]]])  # prediction 0 => 1/2 sum target^2 = 1/2 (1+1+9+1) = 6
    assert_close(loss(x._replace(head=head), LAM), t([6.0]))
    # target equal to the prediction [1, -1] everywhere => 0
    assert_close(loss(x._replace(obs1=x.obs1 * 0 + t([1.0, -1.0])), LAM), t([0.0]))


def test_trains_representation_and_heads() -> None:
    gens = [torch.Generator().manual_seed(0)]
    shape = HeadShape(z_dim=2, act_dim=1, obs_dim=2, width=4, layer_norm=True)
    for name in AUX_LOSSES.names():
        cls = AUX_LOSSES.get(name)
        # predict trains only its head (thesis section 4.1), every robotic prior trains g, no head
        assert cls.trains_representation is (name != "predict"), name
        assert (cls().init_head(shape, gens) is None) is (name != "predict"), name
