"""The printed report of bench/study.py (its numbers come from ``study.summarise``)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from roboaux_lab.studies import JobSpec

COLUMNS = (  # (header, width, row key or callable); seconds unless stated
    ("env", 19, "env"),
    ("S", 3, "members"),
    ("n", 3, "n"),
    ("start", 7, "startup_s"),
    ("1st extra", 10, "first_extra_s"),
    ("steady/ep", 10, "steady_s"),
    ("/member-ep", 11, lambda r: r["steady_s"] / r["members"]),
    ("eval pass", 10, "eval_pass_s"),
    ("ckpt", 6, "checkpoint_s"),
    ("pack h", 7, lambda r: r["total_s"] / 3600),
    ("cpu", 5, "cpu_share"),
)


def describe(pack: Sequence[JobSpec]) -> str:
    """A pack's arms with their member counts, in order: ``no aux x3, tc x3``."""
    counts: dict[str, int] = {}
    for j in pack:
        counts[j.arm] = counts.get(j.arm, 0) + 1
    return ", ".join(f"{arm} x{n}" for arm, n in counts.items())


def kinds(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows of packs of one kind (env and arms) merged, with their count ``n``, in first-seen order."""
    out: dict[tuple[str, str], dict[str, Any]] = {}
    for r in rows:
        key = (r["env"], r["arms"])
        if key in out:
            out[key]["n"] += 1
        else:
            out[key] = {**r, "n": 1}
    return list(out.values())


def table(rows: list[dict[str, Any]]) -> None:
    print("".join(f"{h:>{w}}" if i else f"{h:<{w}}" for i, (h, w, _) in enumerate(COLUMNS)) + "  arms")
    for r in kinds(rows):
        cells = []
        for i, (_, w, key) in enumerate(COLUMNS):
            v = key(r) if callable(key) else r[key]
            cells.append(f"{v:<{w}}" if i == 0 else f"{v:>{w}}" if isinstance(v, int) else f"{v:>{w}.2f}")
        print("".join(cells) + f"  {r['arms']}")


def hours(seconds: float | None) -> str:
    return "n/a" if seconds is None else f"{seconds / 3600:.1f} h"


def member_epoch_seconds(rows: list[dict[str, Any]], clock: str = "") -> dict[str, float]:
    """Per env: a member-epoch's seconds in these packs, evaluation and checkpoints included,
    start-up left out (studies.cost.MEMBER_EPOCH_S's unit); ``clock`` "cpu_": the CPU clock's."""
    spent: dict[str, float] = {}
    member_epochs: dict[str, int] = {}
    for r in rows:
        spent[r["env"]] = spent.get(r["env"], 0.0) + r[f"{clock}total_s"] - r[f"{clock}startup_s"]
        member_epochs[r["env"]] = member_epochs.get(r["env"], 0) + r["members"] * r["epochs"]
    return {e: spent[e] / member_epochs[e] for e in spent}


def phase_columns(out: dict[str, Any]) -> tuple[dict[str, dict[str, float]], dict[str, dict[str, float]]]:
    """Per env: bench/phases.py's profile where it ran; else the probe's coarse phases of the
    env's first pack (the runner's packing)."""
    fine = {env: res["phases"] for env, res in out["phases"].items() if "phases" in res}
    coarse: dict[str, dict[str, float]] = {}
    for r in out["projections"][out["main"]]["packs"]:
        if r["env"] not in fine and r["env"] not in coarse and r["coarse_phases_s"]:
            coarse[f"{r['env']} S={r['members']}"] = r["coarse_phases_s"]
    return fine, coarse


def phase_table(cols: dict[str, dict[str, float]]) -> list[str]:
    """Phases as rows, envs as columns: seconds per steady epoch (share of the epoch)."""
    names = list(dict.fromkeys(k for ph in cols.values() for k in ph))
    w = 22
    lines = [f"  {'phase':<20}" + "".join(f"{e:>{w}}" for e in cols)]
    for k in names:
        cells = []
        for ph in cols.values():
            v, total = ph.get(k), sum(ph.values())
            cells.append(f"{'-':>{w}}" if v is None else f"{f'{v:.3f} ({100 * v / total:.0f}%)':>{w}}")
        lines.append(f"  {k:<20}" + "".join(cells))
    lines.append(f"  {'total':<20}" + "".join(f"{sum(ph.values()):>{w}.3f}" for ph in cols.values()))
    return lines


def report(out: dict[str, Any]) -> None:
    st, m = out["settings"], out["machine"]
    quick = "   [--quick: numbers NOT for reporting]" if st["quick"] else ""
    sets = "".join(f", --set {kv}" for kv in st.get("sets", []))
    head = f"{out['jobs']} jobs, full budget, {st['profile']} profile{sets}"
    print(f"\nbench/study.py {out['study']}: {head}{quick}")
    cycles = st["cycles"] or 20
    print(
        f"measured: {out['distinct']} distinct packs, each in a fresh process for {st['epochs']} epochs of "
        f"{cycles} cycles (epoch 1 with its warm-up; epochs >= 2 steady), 1 checkpoint write and 1 "
        f"evaluation pass; {st['workers']} processes at once, 1 thread each; raw env.step rates; "
        f"{len(out['phases'])} phase profile(s)"
    )
    print(
        f"took {m['wall_s'] / 60:.1f} min (started {m['started']}); load average "
        f"{m['loadavg_start'][0]:.2f} at start, {m['loadavg_end'][0]:.2f} at end"
    )
    print(
        "pack time = start + epoch 1 (= steady + 1st extra) + (epochs - 1) x steady + evaluations x "
        "eval pass (scaled to full-length episodes) + epochs x ckpt; packs scheduled greedily in claim order"
    )
    for name, proj in out["projections"].items():
        print(f"\n{name} packs ({len(proj['packs'])} measured), seconds unless stated:")
        if proj["packs"]:
            table(proj["packs"])
        for e in proj["errors"]:
            print(f"  NOT measured: {e}")
        print(
            f"projection, {name} packs: {hours(proj['seconds'])} on {st['workers']} workers in claim order, "
            f"{hours(proj['seconds_costliest_first'])} costliest first (packs' sum {hours(proj['busy_s'])}); "
            f"on the probes' CPU clock {hours(proj['seconds_cpu'])}"
        )
    fine, coarse = phase_columns(out)
    if fine:
        sizes = ", ".join(f"{e} {r['label']}" for e, r in out["phases"].items() if "phases" in r)
        print(f"\nphases (bench/phases.py; {sizes}), seconds per steady epoch (share):")
        print("\n".join(phase_table(fine)))
    if coarse:
        print(
            "\nphases (coarse, timed in the probe of the env's first pack), seconds per steady epoch (share):"
        )
        print("\n".join(phase_table(coarse)))
    rates = ", ".join(f"{e} {r:,.0f}/s" for e, r in out["raw_rates"].items())
    print(
        "\nraw env.step (uniform random actions, resets included, 1 thread, beside the other probes): "
        + rates
        + " (on the CPU clock: "
        + ", ".join(f"{e} {r:,.0f}/s" for e, r in out["cpu_rates"].items())
        + ")"
    )
    print(
        f"physics floor (every job's env steps incl. full-length evaluation at those rates, over "
        f"{st['workers']} cores): {hours(out['floor_s'])} (CPU clock: {hours(out['floor_cpu_s'])})"
    )
    main = out["projections"][out["main"]]["packs"]
    for clock, what in (("", "wall"), ("cpu_", "CPU clock")):
        calib = ", ".join(f'"{e}": {v:.2f}' for e, v in member_epoch_seconds(main, clock).items())
        print(
            f"seconds per member-epoch, {what} ({out['main']} packs; eval, checkpoints in, start-up out): "
            f"{{{calib}}}"
        )
    largest: dict[str, dict[str, Any]] = {}
    for r in main:
        if r["members"] > largest.get(r["env"], {"members": 0})["members"]:
            largest[r["env"]] = r
    print(
        "largest pack per env (memory at a full replay, runner/memory.py's estimate): "
        + ", ".join(
            f"{e} {r['members']} ({r['memory_estimate_bytes'] / 2**30:.1f} GiB)" for e, r in largest.items()
        )
    )
    for note in out["notes"]:
        print(f"note: {note}")
    summary = [
        f"{n} {hours(p['seconds'])} (CPU clock {hours(p['seconds_cpu'])})"
        for n, p in out["projections"].items()
    ]
    runner, seed = (out["projections"].get(k, {}).get("seconds") for k in ("runner", "seed-only"))
    ratio = f"; runner / seed-only = {runner / seed:.2f}" if runner and seed else ""
    print(f"\nsummary: {', '.join(summary)}; physics floor {hours(out['floor_s'])}{ratio}")
