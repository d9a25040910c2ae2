"""Every gradient path against autograd on the torch ops, on the jobs the study files run.

Paths under test: ``manual`` on the fused C kernels (manual-c) and on the torch ops
(manual-torch), and ``autograd`` with the fused LN + ReLU op (autograd-c); the reference is
``autograd`` on the torch ops. Cases: every arm of every study file (studies/*.toml) under every
profile of ``roboaux_lab.config.PROFILES``, resolved as ``roboaux study run --profile`` would,
at the real sizes (width 64, depth 2, batch 64, the four envs' observation and action sizes),
a pack of 1, and the all-four-losses arm on Humanoid as a pack of 3. Ids:
study/arm/profile/env/path[/from-driver].

1. One update from initialisation, every arm on each of the four envs' sizes: every optimiser's
   flat gradient (the main step's actor and critic sets, the aux step's sets), set by set and
   tensor by tensor.
2. One update from the state of 300 updates (Adam's moments and step count non-zero, the
   normaliser's constants), copied as a checkpoint holds it into a fresh agent on each path and
   on the reference: the gradients, and the parameter steps. The driver (the path that ran the
   300) is the job's own (manual-c; autograd-c for a profile on autograd) in the default run,
   and each path under test itself in the ``slow`` run, which covers every env; the driver's
   own next update must equal a fresh agent's given its state bit for bit (the copy is all an
   update reads). Two trajectories 300 updates apart are not compared: Adam turns a near-zero
   gradient into a step of +-lr whose sign is the rounding's, so they drift apart chaotically
   (docs/fidelity.md; :func:`test_trajectories_drift_apart_as_the_docs_say` measures how far).
3. Where the manual path refuses a config (``ManualPath.supports`` gives a reason: the ``sb3``
   profile's action at the critic's input), building it raises that refusal, and the job as the
   study resolves it trains on autograd.

Tolerance. The paths evaluate the same float32 formulas in different orders (C loops, bmm, the
fused op, autograd's kernels), so their gradients differ by rounding: sums over a batch of 64
rows and 64 units, through LayerNorm's backward, which subtracts means and so cancels. Measured
on the 2-core development machine (norm-relative, worst tensor of any case, any path): 4.4e-6
at initialisation (the critic's output bias, a batch sum of TD errors), 4.9e-6 after 300
updates, against a unit roundoff of 6e-8. GRAD_TOL = 5e-5 leaves 10x for other CPUs' rounding;
a wrong sign, factor or term is far above it (a 1e-4 scaling of the LayerNorm gains' gradients
fails every case). The error is norm-relative, not elementwise: gradients cross zero, where an
elementwise relative error is unbounded; a tensor whose gradient is below FLOOR x its set's norm
is measured on its set's scale. Parameter steps after 300 updates: Adam divides by sqrt(v),
which enlarges the gradient's rounding where v is small: measured up to 2.7e-5, STEP_TOL =
3e-4. From initialisation the parameters are not compared: Adam's first step is lr x sign(g)
per entry, so an entry whose sign is rounding moves by 2 lr on one path.

Ill-conditioned states. Those figures are float32's rounding on well-conditioned updates; a
state can amplify it past GRAD_TOL on every float32 path alike. Measured:
tune-aux-weights-halfcheetah-best's best arm (thesis, HalfCheetah; tc weight 5.9, repeat 1.8)
after 300 updates has a temporally collapsed critic representation, |z1 - z0| = 4e-3 against
|z| = 4.9 (1.1 x |z| in its defaults arm and in joint-losses/all), and the repeat term's gradient is
c (dz_k - dz_j): a difference of differences of z, whose float32 relative error is 1.3e-4 (2e-7
in those arms). It dominates the critic's aux gradient (no cancellation between terms: ||sum|| /
sum ||term|| = 1.000), so the aux critic.repr tensors are 8e-5 to 2.1e-4 from a float64
reference of the same update on every float32 path, the torch-ops reference included (reference
8.4e-5, 1.1e-4, 1.4e-4 on batches 300-302; manual-c 9.0e-5, 1.1e-4, 2.1e-4; every other set
within 4e-6). So an error over its tolerance is measured again against that float64 reference
(:func:`path_equivalence_cases.update64`: the reference path in float64 from the same state, on
the same batch cast), within the larger of the tolerance and ROUND_K = 4 x the float32
reference's own error against it (the worst tensor of the set: measured, the paths reach at most
1.5 x it). A 1e-4 scaling of the C kernels' LN gain gradients still fails every case with
LayerNorm (all but the sb3 profile's); confined to the critic's aux step it fails the
halfcheetah-best arm from initialisation but not after 300 (within float32's own error there;
1e-3 fails).

ReLU kinks. The gradient is discontinuous where a ReLU's input is 0, and an input within
rounding of 0 can fall on the other side on one path. Seen once in the ~1,500 cases of the full
run: individual-losses/predict/thesis/Ant, from manual-c's state, batch 300 (the critic head's
unit 16 of row 24 is 4.9e-8 on the C kernels, 0.0 on the torch ops; float64 sides with the C
kernels), which moved the critic's gradient by 3-8%. A case over the tolerance is therefore
measured again on RETRIES more batches from the same state and fails if any of them is over it
too: a wrong formula is wrong on every batch, a kink does not repeat.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator
from typing import Any

import path_equivalence_cases as pc
import pytest
from path_equivalence_cases import Case, GradPath
from torch import Tensor

from roboaux_lab.agent.gradients import GradientPathError
from roboaux_lab.config import PROFILES
from roboaux_lab.studies import load_study, study_files

GRAD_TOL, FLOOR, STEP_TOL = 5e-5, 1e-3, 3e-4
ROUND_K = 4.0  # a path over the tolerance may be this many times float32's own error (docstring)
UPDATES = 300
RETRIES = 2
ENVS = list(pc.ENV_DIMS)
FIRST = "HalfCheetah-v5"  # the default run's env for the 300-update cases


def _first(cases: list[Case]) -> list[Any]:
    return [pytest.param(case, name, id=f"{case.id}/{name}") for case in cases for name in pc.UNDER_TEST]


def _job_path(case: Case) -> str:
    """The path the job itself trains on: its ddpg.backprop, on the C kernels."""
    if case.cfg.ddpg.backprop == "manual" and case.manual_refusal is None:
        return "manual-c"
    return "autograd-c"


def _later(cases: list[Case], own: bool, *marks: Any) -> list[Any]:
    """(case, path, driver: the path whose UPDATES updates make the state): each path its own
    (``own``), else the job's path for every path."""
    return [
        pytest.param(case, name, driver, id=f"{case.id}/{name}/from-{driver}", marks=marks)
        for case in cases
        for name in pc.UNDER_TEST
        for driver in [name if own else _job_path(case)]
    ]


ALL = pc.cases(envs=ENVS)
PACKED = [c.packed(3) for c in ALL if c.id.startswith("joint-losses/all/") and c.id.endswith("/Humanoid")]
ONE_STEP = ALL + PACKED
LATER = _later([c for c in ALL if c.cfg.env.id == FIRST], False)
_DEFAULT = {p.id for p in LATER}
LATER_ALL = [p for p in _later(ALL, True, pytest.mark.slow) if p.id not in _DEFAULT]


class Runs:
    """Each computation once per module: cases with the same key (the config but its env id,
    the sizes, the pack) share it, and so do the paths' one reference at initialisation."""

    def __init__(self) -> None:
        self.first: dict[tuple[Any, GradPath, int], pc.Step] = {}
        self.states: dict[tuple[Any, str], tuple[list[Any], dict[str, Tensor], pc.Step]] = {}
        self.later: dict[tuple[Any, str, GradPath, int], pc.Step] = {}
        self.exact: dict[tuple[Any, str | None, int], pc.Step] = {}
        self.worst: dict[str, dict[str, tuple[float, str]]] = {}  # what the summary prints
        self.kinks: list[str] = []
        self.rounded: list[str] = []  # within the tolerance only against float64

    def first_update(self, case: Case, path: GradPath, index: int = 0) -> pc.Step:
        """The first update on ``path`` of a fresh agent, on batch ``index``."""
        key = (case.key, path, index)
        if key not in self.first:
            with pc.on_path(path[1]):
                self.first[key] = pc.update(pc.agent(case, path[0]), pc.batch(case, index))
        return self.first[key]

    def state(self, case: Case, driver: str) -> tuple[list[Any], dict[str, Tensor], pc.Step]:
        """The full state after UPDATES updates on ``driver`` (member by member, as a
        checkpoint holds it), the parameters then, and the driver's own next update."""
        key = (case.key, driver)
        if key not in self.states:
            backprop, ops = pc.UNDER_TEST[driver]
            with pc.on_path(ops):
                ag = pc.agent(case, backprop)
                pc.train(ag, case, UPDATES)
                state = [ag.member_state(s) for s in range(case.members)]
                before = pc.params(ag)
                self.states[key] = (state, before, pc.update(ag, pc.batch(case, UPDATES)))
        return self.states[key]

    def next_update(self, case: Case, driver: str, path: GradPath, index: int = UPDATES) -> pc.Step:
        """The next update on ``path`` of a fresh agent given the driver's state, on batch
        ``index``."""
        key = (case.key, driver, path, index)
        if key not in self.later:
            state = self.state(case, driver)[0]
            with pc.on_path(path[1]):
                ag = pc.agent(case, path[0])
                ag.load_member_states(state)
                self.later[key] = pc.update(ag, pc.batch(case, index))
        return self.later[key]

    def exact_update(self, case: Case, driver: str | None, index: int) -> pc.Step:
        """The float64 reference of the update on batch ``index``: from initialisation (driver
        None), or from the driver's state of UPDATES."""
        key = (case.key, driver, index)
        if key not in self.exact:
            if driver is None:
                with pc.on_path(pc.REFERENCE[1]):
                    ag = pc.agent(case, pc.REFERENCE[0])
                state = [ag.member_state(s) for s in range(case.members)]
            else:
                state = self.state(case, driver)[0]
            self.exact[key] = pc.update64(case, state, index)
        return self.exact[key]

    def note(self, what: str, path: str, errors: dict[str, float], case: Case) -> float:
        where = max(errors, key=errors.__getitem__)
        best = self.worst.setdefault(what, {}).get(path, (0.0, ""))
        if errors[where] >= best[0]:
            self.worst[what][path] = (errors[where], f"{case.id} {where}")
        return errors[where]


@pytest.fixture(scope="module")
def runs() -> Iterator[Runs]:
    r = Runs()
    yield r
    for what, paths in r.worst.items():  # shown with -s: the numbers the docstring quotes
        for path, (err, where) in sorted(paths.items()):
            print(f"\nworst {what} {path}: {err:.2e} at {where}")
    for kink in r.kinks:
        print(f"\nover the tolerance on one batch only (a ReLU kink): {kink}")
    for case in r.rounded:
        print(f"\nwithin ROUND_K x float32's own error against float64: {case}")


@pytest.fixture(scope="module")
def no_c_kernels() -> bool:
    return pc.c_kernels_missing()


def _path(name: str, no_c_kernels: bool) -> GradPath:
    path = pc.UNDER_TEST[name]
    if path[1] == "c" and no_c_kernels:
        pytest.skip("no C compiler: the kernels cannot be built here")
    return path


def _real_sizes(case: Case) -> None:
    cfg = case.cfg
    assert (cfg.net.width, cfg.net.depth, cfg.ddpg.batch_size) == (64, 2, 64), case.id
    assert (case.obs, case.act) == pc.ENV_DIMS[cfg.env.id]


def _refused(case: Case, path: GradPath) -> bool:
    """Whether the manual path refuses the case; if so, checks the refusal and that the job
    trains on autograd."""
    why = case.manual_refusal
    if path[0] != "manual" or why is None:
        return False
    with pc.on_path(path[1]):
        with pytest.raises(GradientPathError, match=re.escape(why)):
            pc.agent(case, "manual")
        try:
            job = pc.agent(case)  # the config the study resolves, on the path it names
        except GradientPathError as e:
            pytest.fail(f"{case.id}: the job would be refused at its start: {e}")
    assert job.main_path.name == "autograd" and all(g.path.name == "autograd" for g in job.groups)
    return True


Errors = dict[str, tuple[float, float]]
"""{what: (error, its tolerance)}."""


def _plain(mine: pc.Step, ref: pc.Step, before: dict[str, Tensor] | None) -> dict[str, float]:
    out = pc.grad_errors(mine, ref, FLOOR)
    if before is not None:
        out |= {f"step:{k}": v for k, v in pc.step_errors(mine, ref, before).items()}
    return out


def _group(key: str) -> str:
    """A tensor's set ("aux:critic.repr:repr.0.w" -> "aux:critic.repr"); a step's buffer."""
    return ":".join(key.split(":")[:2])


def _errors(
    mine: pc.Step,
    ref: pc.Step,
    before: dict[str, Tensor] | None = None,
    exact: Callable[[], pc.Step] | None = None,
) -> Errors:
    """Every gradient's error against GRAD_TOL; with ``before``, every parameter step's against
    STEP_TOL. An error over its tolerance is measured again against ``exact`` (the float64
    reference), within the larger of the tolerance and ROUND_K x the float32 reference's own
    error there (the worst of its set: what float32 rounding reaches on this case)."""
    assert mine.stats == ref.stats  # the same statistics reported
    out = {
        k: (v, STEP_TOL if k.startswith("step:") else GRAD_TOL) for k, v in _plain(mine, ref, before).items()
    }
    over = [k for k, (e, t) in out.items() if e > t]
    if over and exact is not None:
        f64 = exact()
        assert f64.stats == ref.stats
        mine64, own = _plain(mine, f64, before), _plain(ref, f64, before)
        rounding: dict[str, float] = {}
        for k, e in own.items():
            rounding[_group(k)] = max(rounding.get(_group(k), 0.0), e)
        out |= {k: (mine64[k], max(out[k][1], ROUND_K * rounding[_group(k)])) for k in over}
    return out


def _over(errors: Errors) -> dict[str, str]:
    return {k: f"{e:.2e} > {t:.2g}" for k, (e, t) in errors.items() if e > t}


def _check(
    runs: Runs, what: str, name: str, case: Case, measure: Callable[[int], Errors], index: int
) -> None:
    """Every error within its tolerance on batch ``index``, or else on each of the RETRIES
    batches after it (a ReLU kink: the module's docstring)."""
    errors = measure(index)
    first = _over(errors)
    if first:
        for i in range(index + 1, index + 1 + RETRIES):
            errors = measure(i)
            again = _over(errors)
            assert not again, (
                f"{case.id} on {name}: over the tolerance on batch {index} ({first}) and {i} ({again})"
            )
        runs.kinks.append(f"{case.id} on {name}, batch {index}: {first}")
    base = {k: e for k, (e, t) in errors.items() if e > (STEP_TOL if k.startswith("step:") else GRAD_TOL)}
    if base:
        tols = {k: errors[k][1] for k in base}
        runs.rounded.append(
            f"{case.id} on {name}: " + ", ".join(f"{k} {e:.2e} <= {tols[k]:.2e}" for k, e in base.items())
        )
    for kind in ("gradient", "step"):
        part = {k: e for k, (e, _) in errors.items() if k.startswith("step:") == (kind == "step")}
        if part:
            runs.note(f"{kind} {what}", name, part, case)


# --- the cases ----------------------------------------------------------------------------------


def test_every_arm_of_every_study_under_every_profile_is_a_case() -> None:
    assert {"thesis", "code"} <= set(PROFILES)
    ids = {c.id for c in ONE_STEP}
    files = study_files(pc.STUDIES)
    assert len(files) >= 4
    for path in files:
        spec = load_study(path)
        assert set(spec.envs) <= set(ENVS), spec.envs  # a new env needs its sizes in ENV_DIMS
        for profile in PROFILES:
            for env in ENVS:
                for arm in spec.arms:
                    assert f"{spec.name}/{pc.slug(arm.label)}/{profile}/{env.removesuffix('-v5')}" in ids
    for case in ONE_STEP:
        _real_sizes(case)
    assert {c.members for c in ONE_STEP} == {1, 3}


@pytest.mark.mujoco
def test_the_env_sizes_are_gymnasiums() -> None:
    from roboaux_lab.agent.envs import env_dims, make_env

    for env_id, dims in pc.ENV_DIMS.items():
        env = make_env(env_id)
        assert env_dims(env) == dims, env_id
        env.close()


# --- 1. one update from initialisation ----------------------------------------------------------


@pytest.mark.parametrize(("case", "name"), _first(ONE_STEP))
def test_one_update_from_initialisation(case: Case, name: str, runs: Runs, no_c_kernels: bool) -> None:
    path = _path(name, no_c_kernels)
    _real_sizes(case)
    if _refused(case, path):
        return

    def measure(i: int) -> Errors:
        ref = runs.first_update(case, pc.REFERENCE, i)
        return _errors(runs.first_update(case, path, i), ref, exact=lambda: runs.exact_update(case, None, i))

    _check(runs, "at initialisation", name, case, measure, 0)


# --- 2. one update from the state of 300 ----------------------------------------------------------


@pytest.mark.parametrize(("case", "name", "driver"), LATER + LATER_ALL)
def test_one_update_after_300(case: Case, name: str, driver: str, runs: Runs, no_c_kernels: bool) -> None:
    path = _path(name, no_c_kernels)
    _path(driver, no_c_kernels)
    _real_sizes(case)
    if _refused(case, path):
        return
    _, before, own = runs.state(case, driver)
    mine = runs.next_update(case, driver, path)
    if name == driver:  # the state copied is all an update reads: given it, a fresh agent continues exactly
        assert pc.same(mine, own)

    def measure(i: int) -> Errors:
        ref = runs.next_update(case, driver, pc.REFERENCE, i)
        mine, exact = runs.next_update(case, driver, path, i), lambda: runs.exact_update(case, driver, i)
        return _errors(mine, ref, before, exact)

    _check(runs, "after 300", name, case, measure, UPDATES)


# --- how far two trajectories drift apart (docs/fidelity.md) -------------------------------------

DRIFT_AT = [*range(1, 31), UPDATES]
DRIFT_EARLY = 2e-5
"""docs/fidelity.md: manual and autograd stay within this over the first 30 updates (with caus)."""
CAUS = [c for c in ALL if c.id.startswith("individual-losses/caus/") and c.cfg.ddpg.backprop == "manual"]


def _drift(case: Case) -> dict[int, float]:
    """manual-c against the reference, each its own trajectory on the same batches of the env's
    own (random-action) transitions."""
    return pc.drift(case, pc.env_batches(case), pc.UNDER_TEST["manual-c"], DRIFT_AT)


@pytest.mark.mujoco
def test_trajectories_drift_apart_as_the_docs_say(no_c_kernels: bool) -> None:
    """Within DRIFT_EARLY for 30 updates, then apart as chaotic trajectories are: at 300
    updates, HalfCheetah's measured 5.6e-2."""
    _path("manual-c", no_c_kernels)
    (case,) = [c for c in CAUS if c.id == "individual-losses/caus/thesis/HalfCheetah"]
    d = _drift(case)
    assert max(d[i] for i in range(1, 31)) <= DRIFT_EARLY
    assert 1e-3 <= d[UPDATES] <= 0.3


@pytest.mark.slow
@pytest.mark.mujoco
@pytest.mark.parametrize("case", CAUS, ids=lambda c: c.id)
def test_trajectories_drift_on_every_env(case: Case, no_c_kernels: bool) -> None:
    """The docs' range over the four envs, thesis and code: 1e-6 to 6e-2 at 300 updates."""
    _path("manual-c", no_c_kernels)
    d = _drift(case)
    print(f"\ndrift {case.id}: first 30 {max(d[i] for i in range(1, 31)):.1e}, at {UPDATES} {d[UPDATES]:.1e}")
    assert max(d[i] for i in range(1, 31)) <= DRIFT_EARLY
    assert d[UPDATES] <= 0.3
