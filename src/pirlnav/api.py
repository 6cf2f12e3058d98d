"""The Python API: the whole recipe as functions, which the CLI and the experiments both call.

    from pirlnav import api
    from pirlnav.learn.configs import BCConfig, PPOConfig

    api.make_episodes("val", houses=10, per_house=20)
    demos = api.collect_demos("fe", num=1500, per_house=5)
    bc = api.train_bc(demos.path, BCConfig(total_steps=3_000_000), name="bc")
    rl = api.finetune(PPOConfig(total_steps=5_000_000, critic_until=0.1, warmup_until=0.2),
                      init=bc.path, name="rl")
    print(api.evaluate(rl.path, split="val", num_episodes=200, sample=True).success)

The read-only commands are functions here too (`episode_stats`, `demo_stats`, `show_episode`,
`export_scene`, `plot_runs`, `failures`, `compare`, `teleop`), so every command of the CLI is
one call of this module (or of an experiment built on it: quickstart, reproduce).

Each function takes typed values (configs from `learn/`), does its work under `data_dir`
(houses/, episodes/, demos/, runs/, evals/) and returns a small result object. Problems with
the input raise ValueError subclasses with one-line messages (DatasetError, DemoFileError,
RunError, DeviceError, ...); only `pirlnav.cli` turns them into an error line and exit code 2.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

from pirlnav.layout import (
    checkpoint_file,
    episodes_dir,
    evals_dir,
    frames_dir,
    houses_dir,
    last_checkpoint,
    load_checkpoint,
    run_dir,
)

if TYPE_CHECKING:  # the heavy modules load when a function runs, so `import pirlnav.api` is fast
    from pirlnav.evaluate.evaluator import Summary
    from pirlnav.learn.configs import BCConfig, PPOConfig, PretrainConfig

PathLike = str | os.PathLike
BASELINE_AGENTS = ("random", "forward", "oracle", "fe")
"""Agents `evaluate` knows by name, beside checkpoints and run folders (`fe`: the frontier
expert; `fe:STYLE` names one of its styles)."""


@dataclass(frozen=True)
class HousesResult:
    """What `make_houses` generated (or found in the cache)."""

    cache: Path
    names: list[str]
    mean_rooms: float
    mean_storeys: float


@dataclass(frozen=True)
class EpisodesResult:
    """An episode split written in Habitat's layout."""

    path: Path
    """The split's `<split>.json.gz`."""
    episodes: int
    houses: int

    @property
    def folder(self) -> Path:
        """The folder to hand to `finetune(episodes=...)` and `evaluate(episodes=...)`."""
        return self.path.parent


@dataclass(frozen=True)
class DemosResult:
    """A demo dataset folder and its meta.json."""

    path: Path
    meta: dict = field(repr=False)


@dataclass(frozen=True)
class RunResult:
    """A training run folder: config.json, metrics.jsonl, checkpoints/last.pt."""

    path: Path
    steps: int
    metrics: dict[str, float] = field(repr=False)
    """The last update's logged metrics (loss, accuracy, success, ...)."""

    @property
    def checkpoint(self) -> Path:
        """Its last checkpoint."""
        return last_checkpoint(self.path)


@dataclass(frozen=True)
class EvalResult:
    """An evaluation folder (results.json, results.md, trajectories.npz, videos/)."""

    path: Path
    summary: Summary = field(repr=False)
    house_preset: str = "S"
    """The house preset(s) of the episodes, as `episodes_preset` names them."""
    split: str = "val"
    """The split evaluated: the episode file's name when episodes were given."""

    @property
    def success(self) -> float:
        """Success rate over the evaluated episodes."""
        return self.summary.overall["success"][0]

    @property
    def spl(self) -> float:
        """SPL over the evaluated episodes."""
        return self.summary.overall["spl"][0]


def check_house_preset(preset: str) -> str:
    """`preset` when it names a house preset, else a ValueError listing the known ones."""
    from pirlnav.sim.generate import HOUSE_PRESETS

    if preset not in HOUSE_PRESETS:
        raise ValueError(f"unknown house preset {preset!r}; known: {', '.join(HOUSE_PRESETS)}")
    return preset


def positive(name: str, value: int) -> int:
    """`value` when >= 1, else a ValueError naming it."""
    if value < 1:
        raise ValueError(f"{name} must be at least 1, got {value}")
    return value


def _progress(iterable: Iterable, desc: str, enabled: bool, total: int | None = None):
    from tqdm import tqdm

    # disable=None: a bar on a terminal, nothing in logs and pipes.
    return tqdm(
        iterable,
        desc=desc,
        unit="house",
        dynamic_ncols=True,
        leave=False,
        total=total,
        disable=None if enabled else True,
    )


def make_houses(
    house_preset: str = "S",
    split: str = "train",
    num: int = 10,
    start: int = 0,
    *,
    data_dir: PathLike = "data",
    progress: bool = True,
    benchmark: str = "v2",
) -> HousesResult:
    """Generate (or load from DATA/houses) `num` houses of a split, from its `start`-th, with
    the house generator of `benchmark`."""
    from pirlnav.sim.generate import load_or_generate
    from pirlnav.task.benchmark import get_benchmark
    from pirlnav.task.episodes import split_seeds

    check_house_preset(house_preset)
    version = get_benchmark(benchmark).generator
    seeds = split_seeds(split, positive("num", num), start)
    cache = houses_dir(data_dir)
    names, rooms, storeys = [], 0, 0
    for seed in _progress(seeds, f"houses {house_preset}/{split}", progress):
        house = load_or_generate(cache, house_preset, seed, version=version)
        names.append(house.name)
        rooms += len(house.room_type)
        storeys += house.num_storeys
    return HousesResult(cache, names, rooms / len(seeds), storeys / len(seeds))


def parse_categories(text: str | Sequence[str] | None) -> tuple[str, ...] | None:
    """Goal categories (comma-separated text or a sequence), validated; None means all."""
    from pirlnav.sim.categories import GOAL_CATEGORIES, goal_category_id

    if not text:
        return None
    names = tuple(c.strip() for c in (text.split(",") if isinstance(text, str) else text))
    names = tuple(n for n in names if n)
    for name in names:
        goal_category_id(name)
    return names or GOAL_CATEGORIES


def make_episodes(
    split: str = "val",
    *,
    house_preset: str = "S",
    houses: int | None = None,
    per_house: int | None = None,
    start: int | None = None,
    categories: str | Sequence[str] | None = None,
    scene_format: str = "embedded",
    out: PathLike | None = None,
    data_dir: PathLike = "data",
    progress: bool = True,
    workers: int | None = None,
    goal_floor: str = "any",
    benchmark: str = "v2",
) -> EpisodesResult:
    """Sample `per_house` ObjectNav episodes in each of `houses` houses of a split as
    benchmark `benchmark` samples them (task/benchmark.py) and write them in Habitat's json.gz
    layout to `out` (default DATA/episodes/BENCHMARK/PRESET/SPLIT). Without sizes, val and
    test are the benchmark's full split (v2: 50 houses x 20) and train 400 houses x 20; train
    starts at RL's first house (v2: 500,000, past every demo house) unless `start` says.
    `workers` processes generate and sample the houses (default: one per core from 32 houses
    on); the episodes do not depend on it. `goal_floor` `other` keeps only starts whose
    nearest goal is on another storey (`same`: on the start's; `any`: Habitat's sampling, the
    default)."""
    from pirlnav.task.benchmark import get_benchmark
    from pirlnav.task.dataset import dataset_from_house_seeds, with_scene_format, write_dataset
    from pirlnav.task.episodes import GOAL_FLOORS, SCENE_FORMATS, split_seeds

    check_house_preset(house_preset)
    bench = get_benchmark(benchmark)
    full_houses, full_per_house = bench.split_size(split)
    houses = full_houses if houses is None else houses
    per_house = full_per_house if per_house is None else per_house
    start = bench.start(split, start)
    if goal_floor not in GOAL_FLOORS:
        raise ValueError(f"goal floor must be one of {', '.join(GOAL_FLOORS)}, got {goal_floor!r}")
    if scene_format not in SCENE_FORMATS:
        raise ValueError(
            f"scene format must be one of {', '.join(SCENE_FORMATS)}, got {scene_format!r}"
        )
    cats = parse_categories(categories)
    seeds = split_seeds(split, positive("houses", houses), start)
    # one process per core from 32 houses on (below, starting the processes costs more)
    if workers is None:
        workers = max(1, min(os.cpu_count() or 1, len(seeds) // 16))
    dataset = dataset_from_house_seeds(
        houses_dir(data_dir),
        house_preset,
        seeds,
        positive("per_house", per_house),
        cats,
        workers=positive("workers", workers),
        goal_floor=goal_floor,
        benchmark=bench.name,
        progress=lambda it: _progress(it, f"episodes {house_preset}/{split}", progress, len(seeds)),
    )
    if not dataset.episodes:
        raise ValueError(
            "no episode could be sampled: no house has a reachable goal category"
            + (" on another storey (one-storey houses have none)" if goal_floor == "other" else "")
        )
    if scene_format != "embedded":
        dataset = with_scene_format(dataset, scene_format)
    folder = Path(out) if out else episodes_dir(data_dir, house_preset, split, bench.name)
    path = write_dataset(dataset, folder, split)
    return EpisodesResult(Path(path), len(dataset.episodes), len(dataset.scenes))


def episodes_or_default(
    episodes: PathLike | None,
    *,
    data_dir: PathLike,
    house_preset: str,
    split: str,
    houses: int | None = None,
    per_house: int | None = None,
    benchmark: str = "v2",
) -> Path:
    """`episodes` as given, else DATA/episodes/BENCHMARK/PRESET/SPLIT, sampled first when
    missing (`make_episodes`'s sizes when none are given)."""
    if episodes:
        return Path(episodes)
    folder = episodes_dir(data_dir, check_house_preset(house_preset), split, benchmark)
    if not folder.exists():
        make_episodes(
            split,
            house_preset=house_preset,
            houses=houses,
            per_house=per_house,
            data_dir=data_dir,
            benchmark=benchmark,
        )
    return folder


def collect_demos(
    source: str = "sp",
    split: str = "train",
    *,
    house_preset: str = "S",
    num: int = 100,
    per_house: int = 20,
    envs: int = 32,
    resolution: int = 64,
    keep_failed: bool = False,
    data_dir: PathLike = "data",
    progress: bool = True,
    fe_style: str | None = None,
    benchmark: str = "v2",
) -> DemosResult:
    """Make (or complete) a dataset of `num` expert demos (`sp` shortest path, `fe` frontier
    exploration, in the style `fe_style`: experts/frontier.FE_STYLES, default the benchmark's)
    in the houses of `benchmark`, in DATA/demos/BENCHMARK/SOURCE/PRESET/SPLIT; resumable house
    by house."""
    from pirlnav.experts.collect import collect_demos as collect
    from pirlnav.experts.demos import load_demos

    check_house_preset(house_preset)
    folder = collect(
        source,
        split,
        house_preset,
        positive("num", num),
        data_dir,
        per_house=positive("per_house", per_house),
        num_envs=positive("envs", envs),
        resolution=resolution,
        keep_failed=keep_failed,
        progress=progress,
        fe_style=fe_style,
        benchmark=benchmark,
    )
    return DemosResult(Path(folder), load_demos(folder).meta)


def storey_changing_demos(
    demos: PathLike, out: PathLike, *, data_dir: PathLike = "data"
) -> DemosResult:
    """The demos of a dataset that end on another storey than they start (the climbs and
    descents of M houses) as a dataset of their own in `out`: for `finetune` with the `dapg`
    recipe, a BC loss on the stairs during RL. ValueError when `out` is the dataset itself."""
    from pirlnav.experts.demos import demo_meta, load_demos, write_storey_changing_demos

    src, dst = Path(demos), Path(out)
    load_demos(src)  # one line naming the file if it is not a dataset
    if dst.resolve() == src.resolve():
        raise ValueError(f"{dst}: the storey-changing demos need another folder than the dataset")
    write_storey_changing_demos(src, dst, houses_dir(data_dir))
    return DemosResult(dst, demo_meta(dst))


def _paths(paths: PathLike | Sequence[PathLike]) -> PathLike | list[PathLike]:
    """One path as it is; a sequence of one as that path; several as a list."""
    if isinstance(paths, (str, os.PathLike)):
        return paths
    paths = list(paths)
    if not paths:
        raise ValueError("no folder given")
    return paths[0] if len(paths) == 1 else paths


def _path_json(paths: PathLike | Sequence[PathLike]) -> str | list[str]:
    """How a run's config.json names its input folders: a string, or a list of several."""
    p = _paths(paths)
    return [os.fspath(x) for x in p] if isinstance(p, list) else os.fspath(p)


def _fields_of(config_class, values: dict) -> dict:
    """The entries of `values` that are fields of the dataclass `config_class`."""
    return {k: v for k, v in values.items() if k in config_class.__dataclass_fields__}


def _check_device(device: str) -> None:
    """DeviceError (one line) before any work when the device is malformed or absent."""
    from pirlnav.devices import resolve_device

    resolve_device(device)


def _resumed(run, cfg, resume: bool):
    """(last checkpoint or None, settings) of a BC-style run: on `resume` the run's own
    config.json (RunDir merged the new invocation's overrides) and its own network, should
    the preset have changed since."""
    state = run.load_last() if resume else None
    if resume:
        cfg = type(cfg)(**_fields_of(type(cfg), run.config))
    if state is not None:
        cfg = replace(cfg, policy=state["policy_config"])
    return state, cfg


def _train(trainer, run, state: dict | None, max_updates: int | None) -> RunResult:
    """Continue `trainer` from `state` (when resuming), then train it to its end."""
    if state is not None:
        trainer.load_state_dict(state)
        run.truncate_metrics(trainer.steps)
        print(f"resuming {run.path} at step {trainer.steps} (update {trainer.update})")
    try:
        metrics = trainer.train(max_updates=max_updates)
    finally:
        run.close()
    return RunResult(run.path, trainer.steps, metrics)


def train_bc(
    demos: PathLike | Sequence[PathLike],
    cfg: BCConfig | None = None,
    *,
    name: str | None = None,
    resume: bool = False,
    data_dir: PathLike = "data",
    max_updates: int | None = None,
) -> RunResult:
    """Behaviour cloning on a demo dataset (or several folders, joined) into DATA/runs/NAME
    (default bc-SOURCE-PRESET).

    `resume` continues the run from its last checkpoint with the schedule and settings of its
    config.json (only `cfg.total_steps` may change); `max_updates` stops early (the run stays
    resumable)."""
    from pirlnav.experts.demos import load_demo_folders
    from pirlnav.learn.bc import BCTrainer, bc_frame_cache
    from pirlnav.learn.configs import BCConfig
    from pirlnav.learn.runs import RunDir
    from pirlnav.policy.config import preset as policy_preset
    from pirlnav.task.env import load_houses

    cfg = cfg or BCConfig()
    cfg.validate()
    _check_device(cfg.device)
    policy_preset(cfg.policy_preset, cfg.policy)  # unknown presets and fields fail before any work
    if cfg.encoder and not resume:  # a bad encoder file fails before the run folder exists
        from pirlnav.learn.pretrain import check_encoder_file

        check_encoder_file(cfg.encoder, cfg.policy_preset)
    dataset = load_demo_folders(_paths(demos))
    name = name or f"bc-{dataset.meta.get('source', 'demos')}-{cfg.policy_preset}"
    run = RunDir(
        run_dir(data_dir, name),
        {"command": "bc", "demos": _path_json(demos), **asdict(cfg)},
        resume=resume,
    )
    state, cfg = _resumed(run, cfg, resume)
    houses = load_houses(dataset.episodes, houses_dir(data_dir))
    frames = bc_frame_cache(cfg, dataset, houses, frames_dir(data_dir))
    trainer = BCTrainer(cfg, dataset, houses, run, frames)
    if trainer.encoder_report is not None and state is None:
        print(trainer.encoder_report.summary())
    return _train(trainer, run, state, max_updates)


def train_dagger(
    cfg,
    *,
    episodes: PathLike | None = None,
    house_preset: str = "S",
    houses: int = 400,
    name: str | None = None,
    resume: bool = False,
    data_dir: PathLike = "data",
    max_updates: int | None = None,
    benchmark: str = "v2",
) -> RunResult:
    """DAgger (learn/dagger.py) from the BC checkpoint or run folder `cfg.init` into
    DATA/runs/NAME (default dagger-CHECKPOINT): the learner drives train episodes, the FE
    expert labels every step.

    Episodes: `episodes`, else DATA/episodes/BENCHMARK/HOUSE_PRESET/train (`houses` houses x
    20, sampled when missing). The network is the checkpoint's. `resume` continues the run
    with its own config.json (only the total steps may change)."""
    from pirlnav.layout import checkpoint_file, load_checkpoint
    from pirlnav.learn.configs import DaggerConfig
    from pirlnav.learn.dagger import DaggerTrainer
    from pirlnav.learn.runs import RunDir
    from pirlnav.task.dataset import read_dataset
    from pirlnav.task.env import load_houses

    cfg = cfg or DaggerConfig()
    cfg.validate()
    _check_device(cfg.device)
    init_state = None
    if cfg.init and not resume:
        init_state = load_checkpoint(checkpoint_file(cfg.init))
        if "policy_config" not in init_state:
            raise ValueError(f"{cfg.init}: not a policy checkpoint (no policy_config)")
        cfg = replace(cfg, policy=init_state["policy_config"])
    name = name or f"dagger-{Path(cfg.init).stem if cfg.init else cfg.policy_preset}"
    folder = episodes_or_default(
        episodes,
        data_dir=data_dir,
        house_preset=house_preset,
        split="train",
        houses=houses,
        benchmark=benchmark,
    )
    run = RunDir(
        run_dir(data_dir, name),
        {"command": "dagger", "episodes": str(folder), **asdict(cfg)},
        resume=resume,
    )
    state, cfg = _resumed(run, cfg, resume)
    dataset = read_dataset(folder)
    trainer = DaggerTrainer(
        cfg, dataset, load_houses(dataset, houses_dir(data_dir)), init_state, run
    )
    return _train(trainer, run, state, max_updates)


def finetune(
    cfg: PPOConfig,
    *,
    init: PathLike | None = None,
    episodes: PathLike | Sequence[PathLike] | None = None,
    house_preset: str = "S",
    houses: int = 50,
    name: str | None = None,
    resume: bool = False,
    data_dir: PathLike = "data",
    max_updates: int | None = None,
    benchmark: str = "v2",
) -> RunResult:
    """RL finetuning of a BC checkpoint or run folder `init` with `cfg.recipe` (or PPO from
    scratch with recipe `scratch`) into DATA/runs/NAME (default RECIPE-CHECKPOINT).

    Training episodes: `episodes` (a folder, or several joined), else
    DATA/episodes/BENCHMARK/HOUSE_PRESET/train (`houses` houses x 20 from RL's first train
    house, sampled when missing). Window
    boundaries given as fractions of cfg.total_steps are resolved to absolute steps and saved,
    so a resume with another total keeps them; `resume` takes `init` and `episodes` from the
    run's config.json when they are not given. Under torchrun (WORLD_SIZE > 1) this is one
    DD-PPO worker; only rank 0 writes the run."""
    from pirlnav.layout import checkpoint_file, load_checkpoint
    from pirlnav.learn.configs import PPOConfig
    from pirlnav.learn.distributed import init_from_env
    from pirlnav.learn.finetune import recipe as get_recipe
    from pirlnav.learn.ppo import PPOTrainer
    from pirlnav.learn.runs import RunDir, resumed_config
    from pirlnav.policy.config import preset as policy_preset
    from pirlnav.task.dataset import read_datasets
    from pirlnav.task.env import load_houses

    name = name or f"{cfg.recipe}-{Path(init).stem if init else cfg.policy_preset}"
    run_path = run_dir(data_dir, name)
    if resume:  # every rank: the run's own config, BC start and episodes unless given again
        saved = resumed_config(run_path, asdict(cfg))
        init, episodes = init or saved.get("from"), episodes or saved.get("episodes")
        cfg = PPOConfig(**_fields_of(PPOConfig, saved))
    r = get_recipe(cfg.recipe)
    cfg.validate()
    _check_device(cfg.device)
    cfg = cfg.resolved()
    state0 = None
    if r.from_bc:
        if not init:
            raise ValueError(
                f"recipe {cfg.recipe} needs a BC checkpoint to start from (init; on the "
                "command line --from): a .pt or a run folder"
            )
        state0 = load_checkpoint(checkpoint_file(init))
    else:
        policy_preset(cfg.policy_preset)
    if r.bc_loss and not cfg.demos:
        raise ValueError(f"recipe {cfg.recipe} replays demos: give --demos DEMO_FOLDER (cfg.demos)")
    workers = init_from_env(cfg.sync_frac, device=cfg.device)
    main_rank = workers is None or workers.is_main
    folder = (
        _paths(episodes)
        if episodes
        else episodes_or_default(
            None,
            data_dir=data_dir,
            house_preset=house_preset,
            split="train",
            houses=houses,
            benchmark=benchmark,
        )
    )
    dataset = read_datasets(folder)
    house_list = load_houses(dataset, houses_dir(data_dir))
    ckpt = last_checkpoint(run_path)
    run_cfg = {
        "command": "finetune" if init else "ppo",
        "from": str(init) if init else None,
        "episodes": _path_json(episodes) if episodes else None,
        **asdict(cfg),
    }
    run = RunDir(run_path, run_cfg, resume) if main_rank else None
    demos = demo_houses = None
    if r.bc_loss:
        from pirlnav.experts.demos import load_demos

        demos = load_demos(cfg.demos)
        demo_houses = load_houses(demos.episodes, houses_dir(data_dir))
    trainer = PPOTrainer(
        cfg, dataset, house_list, state0, run, workers, demos, demo_houses, frames_dir(data_dir)
    )
    if resume and ckpt.exists():
        trainer.load_state_dict(load_checkpoint(ckpt))  # every rank: its own envs and RNGs
        if run is not None:
            run.truncate_metrics(trainer.steps)
            print(f"resuming {run.path} at step {trainer.steps} (update {trainer.update})")
    try:
        metrics = trainer.train(max_updates=max_updates)
    finally:
        if run is not None:
            run.close()
    return RunResult(run_path, trainer.steps, metrics)


def make_agent(
    target: PathLike,
    *,
    sample: bool = False,
    seed: int = 0,
    forward_steps: int = 10,
    device: str = "auto",
):
    """A baseline agent by name (random, forward, oracle, fe or fe:STYLE), or the policy of a
    checkpoint .pt or run folder."""
    from pirlnav.evaluate.evaluator import ForwardAgent, FrontierAgent, OracleAgent, RandomAgent
    from pirlnav.evaluate.policy_agent import PolicyAgent

    target = str(target)
    if target == "random":
        return RandomAgent(seed)
    if target == "forward":
        return ForwardAgent(forward_steps)
    if target == "oracle":
        return OracleAgent()
    if target == "fe" or target.startswith("fe:"):
        from pirlnav.experts.collect import check_fe_style

        style = target.partition(":")[2] or "grid"
        check_fe_style(style)
        return FrontierAgent(style, seed)
    if Path(target).suffix == ".pt" or Path(target).is_dir():
        from pirlnav.layout import checkpoint_file

        return PolicyAgent.from_checkpoint(
            checkpoint_file(target), sample=sample, seed=seed, device=device
        )
    raise ValueError(
        f"{target}: not an agent; known: {', '.join(BASELINE_AGENTS)}, "
        "a checkpoint .pt or a run folder"
    )


def evaluate(
    target: PathLike,
    *,
    episodes: PathLike | None = None,
    split: str = "val",
    house_preset: str = "S",
    num_episodes: int | None = None,
    envs: int = 16,
    sample: bool = False,
    seed: int = 0,
    resolution: int = 64,
    video: int = 0,
    forward_steps: int = 10,
    device: str = "auto",
    out: PathLike | None = None,
    data_dir: PathLike = "data",
    benchmark: str = "v2",
    subset: str = "first",
) -> EvalResult:
    """Evaluate an agent (see `make_agent`) on `num_episodes` (default all) of a split:
    success, SPL, soft SPL, distance, per category, 95% intervals clustered by house, `video`
    GIFs, in `out` (default DATA/evals/NAME-PRESET-SPLIT). Episodes: `episodes`, else
    DATA/episodes/BENCHMARK/HOUSE_PRESET/SPLIT (sampled when missing). `subset`: the first
    `num_episodes` of the file (`first`), or as many spread over every house (`houses`: the
    houses in turn, each giving its episode of the category the subset has least of,
    task.dataset.spread_over_houses). A policy sees frames at
    the resolution it was trained on; `resolution` is for baselines."""
    from pirlnav.config import EnvConfig, SimConfig
    from pirlnav.evaluate.run import run_evaluation
    from pirlnav.task.dataset import read_dataset, split_file
    from pirlnav.task.env import load_houses

    _check_device(device)
    agent = make_agent(target, sample=sample, seed=seed, forward_steps=forward_steps, device=device)
    resolution = getattr(agent, "image_size", None) or resolution
    if video < 0 or resolution < 8:
        raise ValueError(f"video must be >= 0 and resolution >= 8 (got {video}, {resolution})")
    if subset not in ("first", "houses"):
        raise ValueError(f"subset must be first or houses, got {subset!r}")
    folder = episodes_or_default(
        episodes, data_dir=data_dir, house_preset=house_preset, split=split, benchmark=benchmark
    )
    dataset = read_dataset(folder)
    if subset == "houses" and num_episodes:
        from pirlnav.task.dataset import spread_over_houses

        dataset = spread_over_houses(dataset, positive("num_episodes", num_episodes))
    houses = load_houses(dataset, houses_dir(data_dir))
    preset = episodes_preset(dataset, house_preset)
    if episodes:  # the split the file names (Habitat's {split}.json.gz), not --split's default
        split = (split_file(folder) if folder.is_dir() else folder).name.removesuffix(".json.gz")
    n = positive("num_episodes", num_episodes) if num_episodes else None
    cfg = EnvConfig(
        sim=SimConfig(height=resolution, width=resolution),
        num_envs=positive("envs", envs),
        seed=seed,
    )
    label = (Path(target).stem if str(target) not in BASELINE_AGENTS else str(target)).replace(
        ":", "-"
    )
    out_dir = Path(out or evals_dir(data_dir, f"{label}-{preset}-{split}"))
    from pirlnav.task.benchmark import dataset_benchmark

    extra = {"split": split, "preset": preset, "benchmark": dataset_benchmark(dataset)}
    summary, _ = run_evaluation(agent, str(target), dataset, houses, out_dir, cfg, n, video, extra)
    return EvalResult(out_dir, summary, preset, split)


def pretrain_encoder(
    cfg: PretrainConfig | None = None,
    *,
    out: PathLike | None = None,
    data_dir: PathLike = "data",
    benchmark: str = "v2",
) -> tuple[Path, dict]:
    """Self-supervised (BYOL) pretraining of `cfg.policy_preset`'s visual encoder on frames
    rendered in the first `cfg.houses` train houses of `cfg.house_preset`; writes the encoder to
    `out` (default DATA/encoders/PRESET-HOUSEPRESET.pt) and a .json of what made it beside it.
    Returns (path, that metadata), for `train_bc(..., BCConfig(encoder=path))`."""
    from pirlnav.learn.configs import PretrainConfig
    from pirlnav.learn.pretrain import pretrain_encoder as pretrain
    from pirlnav.learn.pretrain import train_houses
    from pirlnav.policy.config import preset as policy_preset

    cfg = cfg or PretrainConfig()
    cfg.validate()
    policy_preset(cfg.policy_preset)  # a ValueError naming the presets, before any house is made
    check_house_preset(cfg.house_preset)
    path = Path(out or Path(data_dir) / "encoders" / f"{cfg.policy_preset}-{cfg.house_preset}.pt")
    houses = train_houses(data_dir, cfg.house_preset, cfg.houses, benchmark)
    return path, pretrain(cfg, houses, path)


def agreement(
    target: PathLike,
    demos: PathLike,
    *,
    envs: int = 16,
    stairs: bool = False,
    data_dir: PathLike = "data",
) -> dict:
    """How a policy (a checkpoint or run folder) imitates its expert along demos, replayed
    with teacher forcing (learn/diagnose.demo_agreement: per-action accuracy, agreement along
    the demo, STOP probabilities, the goal-distance head's error). `stairs` adds the stairs
    probe (evaluate/stairs.stairs_probe) of the demos that change storey, and the result is
    then {"agreement": ..., "stairs": ...}."""
    from pirlnav.experts.demos import load_demos
    from pirlnav.learn.diagnose import demo_agreement
    from pirlnav.policy.net import policy_from_state
    from pirlnav.task.env import load_houses

    envs = positive("envs", envs)
    policy = policy_from_state(load_checkpoint(checkpoint_file(target))).eval()
    dataset = load_demos(demos)
    houses = load_houses(dataset.episodes, houses_dir(data_dir))
    r = demo_agreement(policy, dataset, houses, envs)
    if stairs:
        from pirlnav.evaluate.stairs import stairs_probe

        r = {"agreement": r, "stairs": stairs_probe(policy, dataset, houses, envs)}
    return r


def episodes_preset(dataset, default: str) -> str:
    """The house preset of a dataset's embedded houses (`S+M` for several), read from their
    scene ids; `default` when none is an embedded house (HM3D's scenes)."""
    from pirlnav.task.episodes import parse_scene_id

    presets = set()
    for scene in {e.scene_id for e in dataset.episodes}:
        try:
            presets.add(parse_scene_id(scene)[0])
        except ValueError:
            continue
    return "+".join(sorted(presets)) or default


# -- the read-only commands: statistics, pictures, comparisons ---------------------------------


def episode_stats(episodes: PathLike, *, data_dir: PathLike = "data") -> dict:
    """A split's statistics (`pirlnav episodes stats`, task/episode_stats.py): counts by
    category and storey change, geodesic distance, geodesic/Euclidean ratio and first-frame
    goal visibility; storeys and first frames need embedded houses and are left out for
    others (HM3D's)."""
    from pirlnav.task.dataset import read_dataset
    from pirlnav.task.env import load_houses
    from pirlnav.task.episode_stats import episode_stats as stats
    from pirlnav.task.episodes import parse_scene

    dataset = read_dataset(episodes)
    try:
        for scene in dataset.scenes:
            parse_scene(scene)
        houses = load_houses(dataset, houses_dir(data_dir))
    except ValueError:  # not embedded houses (HM3D): no storeys or first frames
        houses = None
    return stats(dataset, houses)


def episode_stats_table(columns: dict[str, dict]) -> str:
    """A markdown table of `episode_stats` of several splits (name: stats) beside HM3D
    ObjectNav's published numbers (docs/benchmark.md)."""
    from pirlnav.task.benchmark import HM3D_REFERENCE
    from pirlnav.task.episode_stats import stats_markdown

    return stats_markdown(columns, HM3D_REFERENCE)


@dataclass(frozen=True)
class SceneExport:
    """An embedded house written as a habitat-sim scene."""

    house: str
    instances: int
    """Object instances in the semantic scene."""
    paths: dict[str, Path]
    """glb, semantics and configs by kind (sim/export.py)."""


def export_scene(
    house: str, out: PathLike, *, data_dir: PathLike = "data", benchmark: str = "v2"
) -> SceneExport:
    """Write house `house` (e.g. S-1000000; generated into DATA/houses when missing, with the
    benchmark's house generator) as a habitat-sim scene into `out`."""
    from pirlnav.sim.export import export_scene as export
    from pirlnav.sim.generate import load_or_generate
    from pirlnav.task.benchmark import get_benchmark
    from pirlnav.task.episodes import parse_house_name

    preset, seed = parse_house_name(house)
    h = load_or_generate(
        houses_dir(data_dir),
        check_house_preset(preset),
        seed,
        version=get_benchmark(benchmark).generator,
    )
    paths = export(h, out)
    return SceneExport(h.name, int((h.instance_category[1:] >= 0).sum()), paths)


def show_episode(
    episodes: PathLike,
    *,
    episode: str | None = None,
    index: int = 0,
    resolution: int = 256,
    out: PathLike | None = None,
    data_dir: PathLike = "data",
) -> Path:
    """Draw one episode of a split (or of a demo dataset, with the demo's path) to a PNG:
    egocentric views at its start and a top-down map. `episode`: its id, else its `index` in
    the file; `out` default episode-HOUSE-ID.png. Returns the PNG's path."""
    from pirlnav.experts.demos import load_demos
    from pirlnav.sim.generate import load_or_generate
    from pirlnav.sim.navmesh import build_navgrid
    from pirlnav.task.dataset import read_dataset
    from pirlnav.task.episodes import parse_scene
    from pirlnav.task.show import draw_episode, save_figure_atomic

    if not 8 <= resolution <= 2048:
        raise ValueError(f"resolution (--resolution) must be in 8..2048, got {resolution}")
    demos = load_demos(episodes) if (Path(episodes) / "index.npz").is_file() else None
    dataset = demos.episodes if demos else read_dataset(episodes)
    ids = [e.episode_id for e in dataset.episodes]
    if episode is not None:
        if episode not in ids:
            raise ValueError(f"{episodes}: no episode with id {episode!r}")
        index = ids.index(episode)
    elif not 0 <= index < len(ids):
        raise ValueError(f"index (--index) must be in 0..{len(ids) - 1}, got {index}")
    ep = dataset.episodes[index]
    preset, seed, version = parse_scene(ep.scene_id)
    house = load_or_generate(houses_dir(data_dir), preset, seed, version=version)
    fig = draw_episode(
        house,
        build_navgrid(house),
        ep,
        dataset.goals_of(ep),
        path=demos.poses_of(index)[0] if demos else None,
        resolution=resolution,
    )
    path = Path(out or f"episode-{house.name}-{ep.episode_id}.png")
    save_figure_atomic(fig, path)
    return path


def demo_stats(path: PathLike, *, check: bool = False) -> dict:
    """Statistics of a demo dataset (`pirlnav demos stats`): a project folder through its
    index, a Habitat-Web file or folder without one from its JSON. {meta, indexed, scenes,
    lengths (min, median, max, over_limit: demos PIRLNav's loader drops), action_shares,
    turns (zig-zag and reversal shares), foreign_scenes (not embedded houses: not replayed,
    not verified), checked (with `check`: demos whose Habitat-Web copy matches the index)}."""
    import numpy as np

    from pirlnav.experts.demos import (
        FORK_MAX_REPLAY,
        check_demos,
        load_demos,
        read_habitat_demos,
        turn_patterns,
    )
    from pirlnav.task.episodes import parse_scene_id

    path = Path(path)
    indexed = (path / "index.npz").is_file()
    if check and not indexed:
        raise ValueError(f"{path}: no index.npz to check the Habitat-Web files against")
    demos = load_demos(path) if indexed else read_habitat_demos(path)
    meta = demos.meta
    lengths = np.diff(demos.offsets)
    foreign = []
    for scene in [] if indexed else demos.episodes.scenes:
        try:
            parse_scene_id(scene)
        except ValueError:
            foreign.append(scene)
    steps = max(meta["steps"], 1)
    return {
        "meta": meta,
        "indexed": indexed,
        "scenes": len(demos.episodes.scenes),
        "lengths": None
        if not len(lengths)
        else {
            "min": int(lengths.min()),
            "median": int(np.median(lengths)),
            "max": int(lengths.max()),
            "over_limit": int((lengths + 1 > FORK_MAX_REPLAY).sum()),
            "limit": FORK_MAX_REPLAY,
        },
        "action_shares": {k: v / steps for k, v in meta["action_histogram"].items()},
        "turns": turn_patterns(demos.actions, demos.offsets),
        "foreign_scenes": foreign,
        "checked": check_demos(path) if check else None,
    }


def plot_runs(runs: Sequence[PathLike], out: PathLike, labels: list[str] | None = None) -> Path:
    """A PNG of several runs' curves against env steps (RL: success, critic loss, rates; BC:
    loss, accuracy, rate). Returns its path."""
    from pirlnav.learn.plot import plot_runs as plot

    plot([Path(r) for r in runs], Path(out), labels=labels)
    return Path(out)


def failures(
    evals: Sequence[PathLike],
    out: PathLike | None = None,
    *,
    gifs: bool = True,
    data_dir: PathLike = "data",
) -> dict[str, dict]:
    """Every failed episode of evaluation folders labelled with a failure mode (paper section
    7): failures.json, failures.md and a PNG in `out` (default: the one evaluation folder, else
    ./failures); returns each folder's counts by mode."""
    from pirlnav.evaluate.failures_report import failures_report

    return failures_report(list(evals), out, data_dir, gifs=gifs)


def compare(arms: dict[str, list[PathLike]], gains: Sequence[tuple[str, str]] = ()) -> dict:
    """Arms of evaluations over seeds (evaluate/compare.py): each arm's mean and 95% interval
    over seeds and houses, paired against the first arm with the smallest difference it could
    detect, and each gain (to, from) paired over episodes."""
    from pirlnav.evaluate.compare import compare as compare_arms

    return compare_arms(arms, list(gains))


def compare_table(result: dict) -> str:
    """`compare`'s result as the markdown tables `pirlnav compare` prints."""
    from pirlnav.evaluate.compare import to_markdown

    return to_markdown(result)


@dataclass(frozen=True)
class TeleopPage:
    """What `teleop` serves: the recording sessions of a split's episodes, and where the
    demos go (`serve_teleop` serves it)."""

    teleop: object
    """teleop.sessions.Teleop: the sessions, the journal and the writer."""
    episodes: Path
    out: Path
    """DATA/demos/BENCHMARK/hd/PRESET/SPLIT (nothing is written in practice mode)."""


def teleop(
    episodes: PathLike | None = None,
    *,
    resolution: int = 256,
    practice: bool = False,
    session_timeout: float = 1800.0,
    data_dir: PathLike = "data",
    benchmark: str = "v2",
) -> TeleopPage:
    """The human-demonstration page's sessions over `episodes` (default DATA/episodes/
    BENCHMARK/S/teleop: train episodes of the demo houses, made when missing), recording HD
    demos of one house preset into DATA/demos/BENCHMARK/hd/PRESET/SPLIT."""
    from pirlnav.layout import demos_dir
    from pirlnav.task.benchmark import dataset_benchmark
    from pirlnav.task.dataset import read_dataset
    from pirlnav.task.episodes import parse_scene_id
    from pirlnav.teleop.sessions import Teleop

    if not 16 <= resolution <= 1024:
        raise ValueError(f"resolution (--resolution) must be in 16..1024, got {resolution}")
    if session_timeout <= 0:
        raise ValueError(
            f"session_timeout (--session-timeout) must be positive, got {session_timeout}"
        )
    if episodes:
        folder = Path(episodes)
    else:  # train houses from 0, before RL's first: human demos are demos
        folder = episodes_dir(data_dir, "S", "teleop", benchmark)
        if not folder.exists():
            make_episodes(
                "train",
                house_preset="S",
                houses=400,
                per_house=20,
                start=0,
                out=folder,
                data_dir=data_dir,
                benchmark=benchmark,
            )
    dataset = read_dataset(folder)
    if not dataset.episodes:
        raise ValueError(f"{folder}: has no episodes")
    presets = {parse_scene_id(s)[0] for s in dataset.scenes}
    if len(presets) != 1:
        raise ValueError(f"{folder}: mixes house presets {sorted(presets)}; give one preset")
    preset = presets.pop()
    top = folder if folder.name.endswith(".json.gz") else next(folder.glob("*.json.gz"))
    split = top.name.removesuffix(".json.gz")
    out = demos_dir(data_dir, "hd", preset, split, dataset_benchmark(dataset) or "v2")
    t = Teleop(
        dataset,
        houses_dir(data_dir),
        out,
        split,
        resolution,
        practice,
        session_timeout,
        extra={"preset": preset, "episodes": str(folder)},
    )
    return TeleopPage(t, folder, out)


def check_port(port: int) -> int:
    """`port` when it is a TCP port (0: any free one), else a ValueError."""
    if not 0 <= port <= 65535:
        raise ValueError(f"port (--port) must be in 0..65535, got {port}")
    return port


def serve_teleop(page: TeleopPage, host: str = "127.0.0.1", port: int = 8765) -> None:
    """Serve the page until interrupted (teleop/server.py: Host, Origin and token checks)."""
    from pirlnav.teleop.server import serve

    serve(page.teleop, host, check_port(port))
