"""A store holding one study under two profiles, with known curves (for ``report profiles`` and
``--profile``), and the normalisers study with its shared "initial, no aux" job.

Jobs are the study files' real jobs (``expand``), linked as ``study run`` links them (every arm of
a shared job) and stored with the spec ``study run`` stores, under the store names it uses.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from report_helpers import KEY, arm_of, claim_all, value

from roboaux_lab.config import RunConfig
from roboaux_lab.db import RunStore, init_db
from roboaux_lab.studies import StudySpec, expand, load_study, with_overrides

STUDIES = Path(__file__).resolve().parents[2] / "studies"
SHIFT = {"thesis": 0.0, "code": 50.0}
"""code curves sit 50 above thesis ones: what the 'bugs' changed, known by construction."""
THESIS_CELLS = {("Ant-v5", "no aux"), ("Ant-v5", "tc"), ("Humanoid-v5", "no aux"), ("Humanoid-v5", "tc")}
CODE_CELLS = {("Ant-v5", "no aux"), ("Ant-v5", "tc"), ("Humanoid-v5", "no aux"), ("HalfCheetah-v5", "no aux")}
ENVS = ["Ant-v5", "HalfCheetah-v5", "Humanoid-v5"]


def profile_value(c: RunConfig, epoch: int) -> float:
    return value(arm_of(c), c.seed, epoch) + SHIFT[c.fidelity.profile]


def add(store: RunStore, spec: StudySpec, cells: Iterable[tuple[str, str]] | None = None) -> int:
    """Record the spec's jobs (only ``cells``, if given) as ``study run`` does; return how many."""
    keep = set(cells) if cells is not None else None
    jobs = [j for j in expand(spec) if keep is None or (j.env, j.arm) in keep]
    store.ensure_study(spec.store_name, spec.to_json())
    links = [(j.config, arm) for j in jobs for arm in j.arms]
    store.add_jobs([c for c, _ in links], spec.store_name, [a for _, a in links])
    return len(jobs)


def build_profiles(url: str) -> str:
    init_db(url)
    ind = load_study("individual-losses", STUDIES)
    with RunStore(url) as st:
        thesis = with_overrides(ind, envs=ENVS, budget="smoke")
        code = with_overrides(thesis, profile="code")
        assert (thesis.store_name, code.store_name) == (
            "individual-losses@smoke",
            "individual-losses@smoke+code",
        )
        for spec, cells in ((thesis, THESIS_CELLS), (code, CODE_CELLS)):
            add(st, spec, cells)
            claim_all(st, spec.store_name, lambda c, e: {KEY: profile_value(c, e)})
        # one code run at the full budget (no thesis run there): the default budget stays smoke
        full = with_overrides(ind, envs=["Ant-v5"], seeds=[0], profile="code")
        add(st, full, {("Ant-v5", "no aux")})
        claim_all(st, full.store_name, lambda c, e: {KEY: profile_value(c, e)})
        # normalisers, smoke: every arm, "initial, no aux" linked to the "none, no aux" job
        norms = with_overrides(load_study("normalisers", STUDIES), budget="smoke")
        add(st, norms)

        def grads(c: RunConfig, e: int) -> dict[str, float]:
            m = {KEY: float(e) + 100.0 * ("none", "clip", "initial", "continuous").index(c.norm.name)}
            m |= {"grads/actor": 1e-3 * e, "grads/critic": 1e-1 * e}
            return m | ({"grads/aux": 1e-6 * e} if c.aux.losses else {})

        claim_all(st, norms.store_name, grads)
    return url
