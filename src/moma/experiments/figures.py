"""The figures of the paper, as sweeps (and a toy figure that runs today).

Each figure has a "paper" scale, the grid of the paper (algorithms x environments x data sizes x
seeds, at the paper's training lengths), and a "quick" scale: the same code paths on a smaller
grid with shorter training, to check a machine and the pipeline in minutes.

The quick scale shortens training through config overrides whose names are the algorithms'
Config fields (``_QUICK``); the algorithm files own those names, so this table follows them.
The time estimates (``_SECONDS``) are for one run on one core of a 2021-class CPU; once runs of a
kind have completed in a store, the sweep estimates from their measured times instead.
Paper values: the main text gives the experts' returns and a few statements about the curves;
numbers read from the plots are marked as such in ``paper_note``.
"""

from __future__ import annotations

from moma.experiments.spec import FigureSpec

#: The paper's figures (and the toy ones), registered by ``moma.experiments.registry`` when first asked for.
BUILTIN: list[FigureSpec] = []


def register_figure(name: str, figure: FigureSpec) -> None:
    assert name == figure.name
    BUILTIN.append(figure)
from moma.experiments.spec import RunSpec
from moma.paths import paper_experts_dir, released_pin

#: Where the paper's demonstrations live (the authors' release; MOMA_PAPER_EXPERTS overrides it).
#: The path is part of each run's id: a store made elsewhere is recognised when the path matches.
PAPER_DATA = str(paper_experts_dir() or "../shared/data/paper-experts")

HALF_CHEETAH, ANT = "HalfCheetahBulletEnv-v0", "AntBulletEnv-v0"
LUNAR_LANDER, FOREST = "moma/LunarLanderTruncated-v3", "moma/Forest-v0"

#: The experts' returns (the dashed lines): from the README of the paper's data.
EXPERT = {HALF_CHEETAH: 2154.0, ANT: 2585.0, LUNAR_LANDER: 279.0, FOREST: 65.0}

#: Config overrides of the quick scale, per algorithm (field names of its Config).
_QUICK = {
    "bc": {"steps": 5_000},
    "valuedice": {"steps": 5_000},
    "advil": {"steps": 5_000},
    "gail": {"steps": 20_000, "eval_every": 5_000},
    "sqil": {"steps": 20_000, "eval_every": 5_000},
    "adril": {"steps": 20_000, "eval_every": 5_000},
    "dagger": {"rounds": 3},
    "daequil": {"rounds": 3},
}

#: Seconds per run on this kind of machine (one core), by (algorithm, scale). Offline and online:
#: ``python benchmarks/run_cost.py`` on a 2-core AMD EPYC with one other busy process (a sweep's
#: second worker): rates of BC 1390 updates/s, ValueDICE 61, AdVIL 25.5, PPO (GAIL) 720 env
#: steps/s, SAC (SQIL, AdRIL) 56-64; one evaluation (10 episodes) 7-8 s; plus about 10 s to start
#: a process. Checked against whole runs on the same machine: BC 82-124 s (predicted 79 s before
#: start-up), AdRIL 150k steps in 45 min including its evaluations (about 2 h 30 min for 500k;
#: the slice predicts 2 h 11 min). GAIL's has not been checked against a whole run. Ant's runs cost
#: the same as HalfCheetah's within 10% (AdVIL's budget is twice as long there).
_SECONDS = {
    ("bc", "paper"): 90, ("bc", "quick"): 20,
    ("valuedice", "paper"): 8200, ("valuedice", "quick"): 100,
    ("advil", "paper"): 2000, ("advil", "quick"): 215,  # 50k steps on HalfCheetah, 100k on Ant
    ("gail", "paper"): 870, ("gail", "quick"): 75,
    ("sqil", "paper"): 9100, ("sqil", "quick"): 400,
    ("adril", "paper"): 9100, ("adril", "quick"): 370,
    # measured on LunarLander, one core of a shared 2-core AMD EPYC: at paper scale (5 seeds each)
    # DAgger 111-141 s and DAeQuIL 85-107 s a run, quick (2 seeds) 27-28 s and 21-23 s
    ("dagger", "paper"): 125, ("dagger", "quick"): 28,
    ("daequil", "paper"): 100, ("daequil", "quick"): 22,
    ("bounds", "paper"): 20, ("bounds", "quick"): 5,
}


def _estimate(spec: RunSpec, scale: str) -> float:
    seconds = _SECONDS.get((spec.algorithm, scale), 60)
    if spec.algorithm == "advil" and spec.env == ANT and scale == "paper":
        seconds *= 2  # the paper trains AdVIL twice as long on Ant
    return float(seconds)


def _demos(env: str) -> str:
    return f"{PAPER_DATA}/{env}/demos.npz"


def _release(env: str) -> str | bool:
    """The ``trusted`` of a run on the authors' demos.npz (pickled objects): the release's SHA-256,
    so that only that exact file is unpickled, whatever else is found at the same path."""
    return released_pin(f"{env}/demos.npz") or False


def _grid(algorithms, envs, sizes, seeds, scale):
    """Runs over algorithms x envs x sizes x seeds (per-environment settings: the algorithms' presets)."""
    specs = []
    for env in envs:
        for algorithm in algorithms:
            overrides = dict(_QUICK.get(algorithm, {})) if scale == "quick" else {}
            for n in sizes(env):
                for seed in seeds:
                    specs.append(RunSpec(algorithm, env, seed=seed, data=_demos(env) if n else None,
                                         n_trajectories=n, overrides=overrides,
                                         trusted=_release(env) if n is not None else False))
    return specs


# -- offline: J against the number of expert trajectories (BC, ValueDICE, AdVIL) ---------------

def _offline_runs(scale: str) -> list[RunSpec]:
    if scale == "paper":  # AdVIL's 100k steps on Ant come from its preset (C.3)
        return _grid(["bc", "valuedice", "advil"], [HALF_CHEETAH, ANT], lambda env: [5, 10, 15, 20, 25],
                     range(5), scale)
    return _grid(["bc", "valuedice", "advil"], [HALF_CHEETAH], lambda env: [5, 25], range(2), scale)


register_figure("offline", FigureSpec(
    name="offline",
    title="Offline imitation: J(π) against expert trajectories",
    description="BC, ValueDICE and AdVIL (off-policy Q moments) on PyBullet HalfCheetah and Ant; "
                "each point the mean return of 10 episodes, mean and standard error over 5 seeds.",
    build_runs=_offline_runs,
    x_axis="n_trajectories",
    estimate_s=_estimate,
    expert={HALF_CHEETAH: EXPERT[HALF_CHEETAH], ANT: EXPERT[ANT]},
    paper_note="The paper's text gives the experts' returns only; Table 6 of the supplementary says "
               "BC solves every task with 25 trajectories (about the expert's return).",
    paper={(HALF_CHEETAH, "bc", 25): EXPERT[HALF_CHEETAH], (ANT, "bc", 25): EXPERT[ANT]},
))


# -- online: J against environment steps (GAIL, SQIL, AdRIL) -----------------------------------

def _online_runs(scale: str) -> list[RunSpec]:
    sizes = lambda env: [5 if env == HALF_CHEETAH else 20]  # noqa: E731  (the paper's choice)
    if scale == "paper":
        return _grid(["gail", "sqil", "adril"], [HALF_CHEETAH, ANT], sizes, range(5), scale)
    return _grid(["gail", "sqil", "adril"], [HALF_CHEETAH], sizes, range(2), scale)


register_figure("online", FigureSpec(
    name="online",
    title="Online imitation: J(π) against environment steps",
    description="GAIL, SQIL and AdRIL (reward moments) with 5 expert trajectories on HalfCheetah "
                "and 20 on Ant, 500k environment steps, 5 seeds.",
    build_runs=_online_runs,
    x_axis="env_steps",
    estimate_s=_estimate,
    expert={HALF_CHEETAH: EXPERT[HALF_CHEETAH], ANT: EXPERT[ANT]},
    paper_note="From the text: AdRIL reaches the expert on HalfCheetah and stays there (shown at "
               "500k steps as the expert's return); SQIL rises then collapses.",
    paper={(HALF_CHEETAH, "adril", 500_000): EXPERT[HALF_CHEETAH]},
))


# -- AdRIL's sampling (Figure 7 of the supplementary) ------------------------------------------

def _adril_sampling_runs(scale: str) -> list[RunSpec]:
    specs = []
    for sampling in ("balanced", "standard"):
        overrides = {"sampling": sampling, **(_QUICK["adril"] if scale == "quick" else {})}
        for seed in range(5 if scale == "paper" else 2):
            specs.append(RunSpec("adril", ANT, seed=seed, data=_demos(ANT), n_trajectories=20,
                                 overrides=overrides, trusted=_release(ANT)))
    return specs


register_figure("adril-sampling", FigureSpec(
    name="adril-sampling",
    title="AdRIL on Ant: balanced against standard sampling",
    description="Supplementary Figure 7: sampling expert and learner transitions in equal parts "
                "can make AdRIL's updates more stable.",
    build_runs=_adril_sampling_runs,
    x_axis="env_steps",
    estimate_s=_estimate,
    expert={ANT: EXPERT[ANT]},
    line=lambda spec: f"adril ({spec.overrides.get('sampling')})",
))


# -- interactive: LunarLander and forest navigation (DAgger, DAeQuIL) --------------------------

def _interactive_runs(env: str, paper_seeds: int):
    def build(scale: str) -> list[RunSpec]:
        seeds = range(paper_seeds if scale == "paper" else 2)
        return _grid(["dagger", "daequil"], [env], lambda e: [None], seeds, scale)
    return build


register_figure("lunarlander", FigureSpec(
    name="lunarlander",
    title="LunarLander (legs hidden): J(π) against rounds",
    description="DAgger and DAeQuIL (on-policy Q moments), 10 rounds of 10 trajectories, the "
                "learner's state without the two leg-contact dimensions.",
    build_runs=_interactive_runs(LUNAR_LANDER, 5),
    x_axis="rounds",
    estimate_s=_estimate,
    expert={LUNAR_LANDER: EXPERT[LUNAR_LANDER]},
    paper_note="From the text: both reach the expert (about 280) by the last round.",
    paper={(LUNAR_LANDER, "dagger", 9): 280.0, (LUNAR_LANDER, "daequil", 9): 280.0},  # rounds 0..9
))

register_figure("forest", FigureSpec(
    name="forest",
    title="Forest navigation: distance into the forest against rounds",
    description="DAgger and DAeQuIL with two hand-chosen moments (the crash indicator and the "
                "heading change); J is the final longitudinal position, 10 trials.",
    build_runs=_interactive_runs(FOREST, 10),
    x_axis="rounds",
    y_label="distance into the forest",
    estimate_s=_estimate,
    expert={FOREST: EXPERT[FOREST]},
))


# -- the bounds of Table 1, exactly, on tabular MDPs -------------------------------------------

def _bounds_runs(scale: str) -> list[RunSpec]:
    # Exact computations (LPs), so one seed: more would repeat the same numbers.
    horizons = [5, 10, 20, 40, 80, 160] if scale == "paper" else [5, 10, 20]
    return [RunSpec("bounds", "UNICYCLE", seed=0, overrides={"moments": moments, "horizon": horizon})
            for moments in ("reward", "off-q", "on-q") for horizon in horizons]


register_figure("bounds", FigureSpec(
    name="bounds",
    title="Imitation gap against the horizon on UNICYCLE (Table 1)",
    description="The largest gap of a learner that matches each kind of moment to eps, against "
                "the horizon T (moma.tabular.bounds): linear in T for reward moments, quadratic for "
                "off-policy Q, and quadratic for on-policy Q on UNICYCLE, which is not recoverable.",
    build_runs=_bounds_runs,
    x_axis="horizon",
    y_label="imitation gap J(π_E) − J(π)",
    y_key="gap",
    estimate_s=_estimate,
    line=lambda spec: spec.overrides["moments"],
))


# -- the toy figures (the stand-in trainer) ----------------------------------------------------

def _toy_runs(scale: str) -> list[RunSpec]:
    sizes, seeds = ([1, 4, 16], range(2)) if scale == "quick" else ([5, 10, 15, 20, 25], range(5))
    steps = 100 if scale == "quick" else 400
    return [
        RunSpec("toy", "toy-env", seed=seed, n_trajectories=n, overrides={"rate": rate, "steps": steps})
        for rate in (0.5, 2.0) for n in sizes for seed in seeds
    ]


def _toy_line(spec: RunSpec) -> str:
    return "fast" if spec.overrides.get("rate", 1.0) > 1.0 else "slow"


register_figure("toy", FigureSpec(
    name="toy",
    title="Toy: J against the number of trajectories",
    description="The stand-in trainer (moma.experiments.toy), to check the runner, the executors and "
                "the report end to end. Its reference values are made up for the same purpose.",
    build_runs=_toy_runs,
    x_axis="n_trajectories",
    estimate_s=lambda spec, scale: 0.5,
    expert={"toy-env": 100.0},
    line=_toy_line,
    paper={("toy-env", "fast", 16): 87.5, ("toy-env", "fast", 25): 90.0},
    paper_note="Made-up reference values (the toy has no paper).",
))

register_figure("toy-curve", FigureSpec(
    name="toy-curve",
    title="Toy: J against training steps",
    description="The stand-in trainer's learning curves, to check curve figures.",
    build_runs=lambda scale: [
        RunSpec("toy", "toy-env", seed=seed, n_trajectories=16,
                overrides={"rate": rate, "steps": 100 if scale == "quick" else 400, "eval_every": 20})
        for rate in (0.5, 2.0) for seed in range(2 if scale == "quick" else 5)
    ],
    x_axis="env_steps",
    estimate_s=lambda spec, scale: 0.5,
    expert={"toy-env": 100.0},
    line=_toy_line,
))
