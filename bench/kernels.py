"""The fused LayerNorm + ReLU kernels against an earlier build: the same bits, and the time.

Builds ``roboaux_lab/agent/kernels.c`` as of ``--against`` (default: e50c999, the last
one-row-at-a-time kernels) and the working tree's, each with ``kernels.FLAGS`` and the same
compiler, into a temp dir, and loads the old revision's ``kernels.py`` wrappers beside today's.

1. Bits: ``--cases`` random problems, N in 1..80, B in 1..300, D in {17, 64, 65, 100, 256}
   (at most ``--max-elems`` floats per tensor), gamma and beta as views into a wider buffer
   (member strides), ``rows`` in 0..B, with and without parameter gradients, into fresh tensors
   or into flat-buffer views; values scaled over decades, negative, with zeros, -0, denormals,
   NaN, +-inf and overflowing sums mixed in (in h, gy, out, gamma, beta); half the cases with
   torch's flush-denormal mode on, as the trainer runs. Both builds get the same inputs (the
   backward the old forward's statistics); every output is compared bit for bit (int32 views).
   A differing bit outside NaNs, or a NaN where the other has none: printed, exit status 1.
   Outputs whose NaNs alone differ (their sign: x86 returns the first operand's NaN when both
   addends are NaN, and C leaves the operand order of a + b to the compiler; the old build is
   not consistent there either, its vector loops and scalar tails order them differently) are
   counted apart; they occur where one reduction meets NaNs of both signs (an input NaN and
   the negative default NaN of inf - inf).
2. Time: the trainer's shapes, each call through its own revision's wrapper (what an update
   pays) and the C call alone, old and new interleaved over ``--rounds`` rounds of ``--reps``
   calls, this thread's CPU clock; medians and old / new.

    OMP_NUM_THREADS=1 .venv/bin/python bench/kernels.py [--against REV] [--source PATH] [--cases 300]
        [--rounds 7] [--reps 400] [--no-timing]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import ctypes  # noqa: E402
import importlib.util  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from functools import partial  # noqa: E402
from pathlib import Path  # noqa: E402
from types import ModuleType  # noqa: E402

import torch  # noqa: E402
from torch import Tensor  # noqa: E402

from roboaux_lab.agent import kernels  # noqa: E402
from roboaux_lab.stacked import LN_EPS  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SHAPES = ((12, 64, 64), (6, 256, 64), (72, 64, 64), (36, 128, 64), (3, 1, 64))  # the trainer's
WIDTHS = (17, 64, 65, 100, 256)
Side = tuple[ModuleType, ctypes.CDLL]  # a revision's wrappers and its build
SPECIAL = (float("nan"), float("inf"), -float("inf"), 0.0, -0.0, 1e-40, -1e-40, 3e38, -3e38)


def revision(rev: str, path: str, dest: Path) -> Path:
    """``path`` as of ``rev``, written to ``dest``."""
    cmd = ["git", "-C", str(ROOT), "show", f"{rev}:{path}"]
    text = subprocess.run(cmd, check=True, capture_output=True).stdout
    dest.write_bytes(text)
    return dest


def build(src: Path, out: Path) -> ctypes.CDLL:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        sys.exit("bench/kernels.py: no C compiler (set CC)")
    subprocess.run([cc, *kernels.FLAGS, str(src), "-o", str(out), "-lm"], check=True)
    return kernels.declare(ctypes.CDLL(str(out)))


def module(path: Path, name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def spiked(t: Tensor, g: torch.Generator, rate: float) -> Tensor:
    """t with a fraction ``rate`` of its entries replaced by special values (in place)."""
    if rate > 0:
        flat = t.view(-1)
        hit = torch.rand(flat.shape, generator=g) < rate
        pick = torch.randint(len(SPECIAL), (int(hit.sum()),), generator=g)
        flat[hit] = torch.tensor(SPECIAL)[pick]
    return t


def case(g: torch.Generator, max_elems: int) -> dict:
    d = WIDTHS[int(torch.randint(len(WIDTHS), (1,), generator=g))]
    while True:
        n, b = int(torch.randint(1, 81, (1,), generator=g)), int(torch.randint(1, 301, (1,), generator=g))
        if n * b * d <= max_elems:
            break
    rate = float(torch.tensor([0.0, 0.0, 1e-3, 0.02, 0.2])[torch.randint(5, (1,), generator=g)])

    def data(*shape: int) -> Tensor:
        scale = 10 ** float(torch.randint(-3, 4, (1,), generator=g))
        x = torch.randn(*shape, generator=g) * scale + float(torch.randn(1, generator=g)) * scale
        x[torch.rand(shape, generator=g) < 0.05] = 0.0  # exact zeros: ReLU and mask edges
        return spiked(x, g, rate)

    bank = data(n, 3 * d + 11)  # gamma and beta: views with member stride 3d + 11
    flat = torch.full((n, 3 * d + 5), float("nan"))  # the flat gradient buffer for dest
    return {
        "h": data(n, b, d),
        "gy": data(n, b, d),
        "gamma": bank[:, 3 : 3 + d].view(n, 1, d),
        "beta": bank[:, 2 * d + 7 : 3 * d + 7].view(n, 1, d),
        "rows": int(torch.randint(0, b + 1, (1,), generator=g)),
        "dest": flat,
        "random_out": bool(torch.rand(1, generator=g) < 0.2),
        "ftz": bool(torch.rand(1, generator=g) < 0.5),
        "spec": f"N={n} B={b} D={d} spikes={rate}",
    }


def outputs(mod: ModuleType, lib: ctypes.CDLL, c: dict, stats: tuple[Tensor, Tensor, Tensor] | None) -> list:
    """Every output of both kernels on case c; the backward reads ``stats`` (out, mean, rstd)
    where given, so that both builds' backward sees the same inputs."""
    n, _, d = c["h"].shape
    out, mean, rstd = mod.ln_relu_fwd(lib, c["h"], c["gamma"], c["beta"], LN_EPS)
    o, m, r = stats if stats is not None else (out, mean, rstd)
    res = [out, mean, rstd]
    for rows, params in ((c["rows"], True), (None, True), (c["rows"], False)):
        dh, pg = mod.ln_relu_bwd(lib, c["gy"], o, c["h"], m, r, c["gamma"], rows, params)
        res += [dh, *(pg or ())]
    flat = c["dest"].clone()
    dest = tuple(flat[:, 2 + i * d : 2 + (i + 1) * d].view(n, 1, d) for i in range(3))
    dh, _ = mod.ln_relu_bwd(lib, c["gy"], o, c["h"], m, r, c["gamma"], c["rows"], True, dest)
    return [*res, dh, flat]


def differ(a: Tensor, b: Tensor) -> str | None:
    """None if a and b are the same bits; "nan" if they differ only in which NaN a NaN is."""
    if a.shape == b.shape and torch.equal(a.view(torch.int32), b.view(torch.int32)):
        return None
    nan = a.isnan()
    if (
        a.shape == b.shape
        and torch.equal(nan, b.isnan())
        and torch.equal(a[~nan].view(torch.int32), b[~nan].view(torch.int32))
    ):
        return "nan"
    return "bits"


def check_bits(old: Side, new: Side, cases: int, max_elems: int) -> tuple[int, int]:
    """(cases with any differing bit outside NaNs, cases whose NaNs alone differ in payload)"""
    g = torch.Generator().manual_seed(0)
    bad = nan_only = 0
    for k in range(cases):
        c = case(g, max_elems)
        torch.set_flush_denormal(c["ftz"])
        try:
            ref = old[0].ln_relu_fwd(old[1], c["h"], c["gamma"], c["beta"], LN_EPS)
            if c["random_out"]:  # the backward's mask and statistics from elsewhere, NaN included
                noise = torch.randn(ref[0].shape, generator=g)
                ref = (spiked(noise, g, 0.05), ref[1], spiked(ref[2].clone(), g, 0.05))
            a, b = outputs(*old, c, ref), outputs(*new, c, ref)
        finally:
            torch.set_flush_denormal(False)
        diff = {i: kind for i, (x, y) in enumerate(zip(a, b, strict=True)) if (kind := differ(x, y))}
        if "bits" in diff.values():
            bad += 1
            print(f"case {k} ({c['spec']}, rows={c['rows']}, ftz={c['ftz']}): outputs {diff} differ")
        elif diff:
            nan_only += 1
    return bad, nan_only


def per_call(fn: Callable[[], object], reps: int) -> float:
    t0 = time.thread_time()
    for _ in range(reps):
        fn()
    return (time.thread_time() - t0) / reps * 1e6


def medians(fns: dict[str, Callable[[], object]], rounds: int, reps: int) -> dict[str, float]:
    """us per call of each fn: ``rounds`` rounds in turn (the order flipped every other round)."""
    for fn in fns.values():  # warm-up
        per_call(fn, 20)
    t: dict[str, list[float]] = {k: [] for k in fns}
    items = list(fns.items())
    for r in range(rounds):
        for key, fn in items if r % 2 == 0 else items[::-1]:
            t[key].append(per_call(fn, reps))
    return {k: statistics.median(v) for k, v in t.items()}


def bare(fn: Callable[..., None], args: tuple, keep: tuple) -> None:
    fn(*args)


def shape_calls(old: Side, new: Side, n: int, b: int, d: int) -> dict[str, dict[str, Callable[[], object]]]:
    """Per kernel: the wrapped call (each revision's wrapper) and the bare C call, old and new."""
    g = torch.Generator().manual_seed(1)
    h, gy = torch.randn(n, b, d, generator=g), torch.randn(n, b, d, generator=g)
    bank = torch.randn(n, 3 * d + 11, generator=g)
    gamma, beta = bank[:, 3 : 3 + d].view(n, 1, d), bank[:, 2 * d + 7 : 3 * d + 7].view(n, 1, d)
    flat = torch.empty(n, 3 * d + 5)
    dest = tuple(flat[:, 2 + i * d : 2 + (i + 1) * d].view(n, 1, d) for i in range(3))
    out, mean, rstd = new[0].ln_relu_fwd(new[1], h, gamma, beta, LN_EPS)
    dh = torch.empty_like(h)
    p = [t.data_ptr() for t in (h, gamma, beta, out, mean, rstd, gy, dh, *dest)]
    gs, ps = bank.stride(0), flat.stride(0)
    keep = (h, gy, bank, flat, out, mean, rstd, dh)  # alive while the bare calls hold their addresses
    fwd = (n, b, d, p[0], p[1], gs, p[2], gs, LN_EPS, p[3], p[4], p[5])
    bwd = (n, b, d, b, p[6], p[3], p[0], p[4], p[5], p[1], gs, p[7], p[8], p[9], p[10], ps)
    calls: dict[str, dict[str, Callable[[], object]]] = {"ln_relu_fwd": {}, "ln_relu_bwd": {}}
    for side, (mod, lib) in (("old", old), ("new", new)):
        calls["ln_relu_fwd"][f"w {side}"] = partial(mod.ln_relu_fwd, lib, h, gamma, beta, LN_EPS)
        calls["ln_relu_fwd"][f"C {side}"] = partial(bare, lib.ln_relu_fwd, fwd, keep)
        # as the manual path calls it: the parameter gradients into views of a flat buffer
        args = (lib, gy, out, h, mean, rstd, gamma, b, True, dest)
        calls["ln_relu_bwd"][f"w {side}"] = partial(mod.ln_relu_bwd, *args)
        calls["ln_relu_bwd"][f"C {side}"] = partial(bare, lib.ln_relu_bwd, bwd, keep)
    return calls


def timings(old: Side, new: Side, rounds: int, reps: int) -> None:
    torch.set_flush_denormal(True)  # as the trainer
    print(f"\nus per call, medians of {rounds} interleaved rounds (CPU clock); x = old / new")
    cols = f"{'wrapped: old':>12} {'new':>6} {'x':>5} | {'C: old':>6} {'new':>6} {'x':>5}"
    print(f"{'shape':>14} | {'kernel':<11} | {cols}")
    for n, b, d in SHAPES:
        rep = max(20, reps * 256 // max(256, n * b))  # about the same time per round
        for name, fns in shape_calls(old, new, n, b, d).items():
            m = medians(fns, rounds, rep)
            wx, cx = m["w old"] / m["w new"], m["C old"] / m["C new"]
            print(f"{(n, b, d)!s:>14} | {name:<11} | {m['w old']:12.1f} {m['w new']:6.1f} {wx:5.2f} | "
                  f"{m['C old']:6.1f} {m['C new']:6.1f} {cx:5.2f}", flush=True)  # fmt: skip
    torch.set_flush_denormal(False)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--against", default="e50c999", help="the git revision whose kernels are the reference")
    ap.add_argument(
        "--source", type=Path, default=kernels.SOURCE, help="the new kernels.c (default: the tree's)"
    )
    ap.add_argument("--cases", type=int, default=300, help="random problems compared bit for bit")
    ap.add_argument("--max-elems", type=int, default=1_500_000, help="at most this many floats per tensor")
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--reps", type=int, default=400, help="calls per round at 256 rows (fewer at more)")
    ap.add_argument("--no-timing", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory(prefix="bench-kernels-") as tmp:
        t = Path(tmp)
        old_c = revision(args.against, "roboaux_lab/agent/kernels.c", t / "kernels_old.c")
        old_py = revision(args.against, "roboaux_lab/agent/kernels.py", t / "kernels_old.py")
        old = (module(old_py, "kernels_old"), build(old_c, t / "old.so"))
        new = (kernels, build(args.source, t / "new.so"))
        print(f"kernels.c at {args.against} vs {args.source}, {' '.join(kernels.FLAGS)}")
        bad, nan_only = check_bits(old, new, args.cases, args.max_elems)
        same = args.cases - bad - nan_only
        print(f"bits: {same} of {args.cases} random cases identical in every output, {nan_only} more but for"
              f" the payload of some NaNs (NaN positions identical), {bad} differ")  # fmt: skip
        if not args.no_timing:
            timings(old, new, args.rounds, args.reps)
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
