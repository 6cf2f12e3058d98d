"""The `pirlnav` command line.

Bad input (a missing or corrupt file, an unknown category, an impossible size) ends with one
line on stderr and exit code 2; nothing already on disk is damaged (all writes are atomic).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import replace
from pathlib import Path

from pirlnav.cli_flags import add_config_flags, config_from_args

EXIT_BAD_INPUT = 2
FE_STYLE_NAMES = ("grid", "smooth", "stairs")
"""experts/frontier.FE_STYLES's names (not imported: the parser stays light; a test keeps them
equal)."""
PLAN_HELP = (
    "print the stages left (done, copied from the same finished run, or to run "
    "with an estimate) and the time they would take, then stop without running any"
)


class UsageError(ValueError):
    """Invalid command-line values."""


def _positive(name: str, value: int) -> int:
    from pirlnav.api import positive

    return positive(name, value)


def _check_preset(preset: str) -> str:
    from pirlnav.api import check_house_preset

    return check_house_preset(preset)


def cmd_houses(args) -> None:
    """Generate (or load from the cache) a range of houses of a split."""
    from pirlnav.api import make_houses

    r = make_houses(
        args.house_preset,
        args.split,
        _positive("--num", args.num),
        args.start,
        data_dir=args.data_dir,
        benchmark=args.benchmark,
    )
    print(
        f"{len(r.names)} {args.house_preset} houses of {args.split} in {r.cache}: "
        f"{r.mean_rooms:.1f} rooms and {r.mean_storeys:.2f} storeys on average"
    )


def _houses_flags(p) -> None:
    _house_preset(p)
    _benchmark(p, "the houses (which house generator)")
    p.add_argument("--split", default="train", help="train, val or test (disjoint seed ranges)")
    p.add_argument("--num", type=int, default=10, help="number of houses")
    p.add_argument("--start", type=int, default=0, help="index of the first house in the split")


def cmd_episodes(args) -> None:
    """Sample a split's episodes and write them in Habitat's json.gz layout, or print the
    statistics of a split (`episodes stats DIR`)."""
    from pirlnav.api import make_episodes

    if args.action == "stats":
        _episode_stats(args)
        return
    if args.path:
        raise UsageError(f"unexpected argument {args.path!r} (did you mean `episodes stats`?)")
    sizes = {
        k: _positive(flag, v)
        for k, flag, v in (
            ("houses", "--houses", args.houses),
            ("per_house", "--per-house", args.per_house),
        )
        if v is not None
    }
    r = make_episodes(
        args.split,
        house_preset=args.house_preset,
        start=args.start,
        categories=args.categories,
        scene_format=args.scene_format,
        out=args.out,
        data_dir=args.data_dir,
        goal_floor=args.goal_floor,
        benchmark=args.benchmark,
        **sizes,
    )
    print(f"{r.episodes} episodes in {r.houses} houses ({args.benchmark}) -> {r.path}")


def _episodes_flags(p) -> None:
    p.add_argument(
        "action",
        nargs="?",
        choices=["make", "stats"],
        default="make",
        help="make (default) or stats (counts by category and storey change, "
        "distance and straightness distributions, goal in the first frame)",
    )
    p.add_argument("path", nargs="?", help="`stats`: the split folder or its json.gz")
    p.add_argument(
        "--against",
        nargs="+",
        default=None,
        metavar="DIR",
        help="`stats`: more splits to set beside it (e.g. the same split of benchmark v1)",
    )
    p.add_argument(
        "--json",
        action="store_true",
        help="`stats`: one JSON object of DIR's numbers instead of the table",
    )
    _house_preset(p)
    _benchmark(p)
    p.add_argument("--split", default="val", help="train, val or test")
    p.add_argument(
        "--houses",
        type=int,
        default=None,
        help="number of houses (default: the benchmark's full val / test split, v2: 50; train 400)",
    )
    p.add_argument(
        "--start",
        type=int,
        default=None,
        help="index of the first house in the "
        "split (default 0; train: RL's first house, v2: 500000, past every demo "
        "house)",
    )
    p.add_argument("--per-house", type=int, default=None, help="episodes per house (default 20)")
    p.add_argument(
        "--categories", default=None, help="comma-separated goal categories (default: all six)"
    )
    p.add_argument(
        "--goal-floor",
        default="any",
        help="any (Habitat's sampling), other (only "
        "starts whose nearest goal is on another storey: the episodes that need the "
        "stairs) or same (nearest goal on the start's storey)",
    )
    p.add_argument(
        "--out", default=None, help="output folder (default: DATA/episodes/BENCHMARK/PRESET/SPLIT)"
    )
    p.add_argument(
        "--scene-format",
        default="embedded",
        help="scene_id form: embedded "
        "(embedded/v2/S-000000) or glb (embedded/v2/S-000000.glb, the file "
        "`export-scene` writes; put it in a scenes folder's embedded/v2/)",
    )


def _episode_stats(args) -> None:
    """`episodes stats DIR [--against DIR ...]`: a table of each split's statistics beside
    HM3D's published ones (docs/benchmark.md), or DIR's as one JSON object."""
    from pirlnav.api import episode_stats, episode_stats_table

    if not args.path:
        raise UsageError(
            "episodes stats needs a split folder (or its json.gz), e.g. data/episodes/v2/S/val"
        )
    paths = [args.path, *(args.against or [])]
    columns = {str(p): episode_stats(p, data_dir=args.data_dir) for p in paths}
    if args.json:
        print(json.dumps(columns[str(args.path)], indent=1))
        return
    print(episode_stats_table(columns), end="")


def cmd_export_scene(args) -> None:
    """Write an embedded house as a habitat-sim scene (glb, semantics, configs)."""
    from pirlnav.api import export_scene

    r = export_scene(args.house, args.out, data_dir=args.data_dir, benchmark=args.benchmark)
    print(f"{r.house}: {r.instances} instances -> " + ", ".join(str(p) for p in r.paths.values()))


def _export_scene_flags(p) -> None:
    p.add_argument(
        "house", help="house name, e.g. S-1000000 (generated into DATA/houses when missing)"
    )
    p.add_argument("--out", required=True, help="output folder")
    _benchmark(p, "the house (which house generator)")


def cmd_show(args) -> None:
    """Draw one episode (egocentric views at its start and a top-down map) to a PNG."""
    from pirlnav.api import show_episode

    out = show_episode(
        args.episodes,
        episode=args.episode,
        index=args.index,
        resolution=args.resolution,
        out=args.out,
        data_dir=args.data_dir,
    )
    print(f"wrote {out}")


def _show_flags(p) -> None:
    p.add_argument(
        "episodes",
        help="a split's <split>.json.gz or its folder, or a demo "
        "dataset folder (its path is drawn)",
    )
    p.add_argument("--episode", default=None, help="episode id (default: use --index)")
    p.add_argument("--index", type=int, default=0, help="episode position in the file")
    p.add_argument("--resolution", type=int, default=256, help="egocentric image size")
    p.add_argument("--out", default=None, help="PNG path (default: episode-HOUSE-ID.png)")


def cmd_demos(args) -> None:
    """Generate a demo dataset (resumable), or print the statistics of one."""
    from pirlnav.api import collect_demos

    if args.action in ("stats", "check"):
        if not args.path:
            raise UsageError(
                f"demos {args.action} needs the dataset folder, e.g. "
                "data/demos/sp/S/train, or a Habitat-Web demo file"
            )
        _demo_stats(Path(args.path), check=args.action == "check")
        return
    if args.action == "stairs":
        from pirlnav.api import storey_changing_demos

        if not args.path or not args.out:
            raise UsageError(
                "demos stairs needs the dataset folder and --out DIR, e.g. "
                "demos stairs data/demos/v2/fe/M/train --out data/demos/v2/fe/"
                "M/train-stairs"
            )
        r = storey_changing_demos(args.path, args.out, data_dir=args.data_dir)
        print(f"{r.meta['demos']} demos of {args.path} change storey -> {r.path}")
        return
    if args.path:
        raise UsageError(f"unexpected argument {args.path!r} (did you mean `demos stats`?)")
    r = collect_demos(
        args.source,
        args.split,
        house_preset=args.house_preset,
        num=_positive("--num", args.num),
        per_house=_positive("--per-house", args.per_house),
        envs=_positive("--envs", args.envs),
        resolution=args.resolution,
        keep_failed=args.keep_failed,
        data_dir=args.data_dir,
        fe_style=args.fe_style,
        benchmark=args.benchmark,
    )
    meta = r.meta
    print(
        f"{meta['demos']} {args.source} demos ({meta['steps']} steps, expert success "
        f"{100 * meta['expert_success_rate']:.1f}%) -> {r.path}"
    )


def _demos_flags(p) -> None:
    p.add_argument(
        "action",
        nargs="?",
        choices=["make", "stats", "check", "stairs"],
        default="make",
        help="make (default); stats (also of a Habitat-Web demo "
        "file or folder); check (content/*.json.gz against index.npz); stairs (the "
        "demos that change storey, into --out: for `finetune --recipe dapg`)",
    )
    p.add_argument(
        "path",
        nargs="?",
        help="dataset folder (or Habitat-Web file) for `stats`, `check` and `stairs`",
    )
    p.add_argument("--out", default=None, help="`stairs`: the new dataset's folder")
    p.add_argument(
        "--source",
        default="sp",
        help="sp (shortest path) or fe (frontier exploration); hd demos come from `pirlnav teleop`",
    )
    p.add_argument("--split", default="train", help="train, val or test")
    _house_preset(p)
    p.add_argument("--num", type=int, default=100, help="number of demos in the dataset")
    p.add_argument("--per-house", type=int, default=20, help="episodes tried per house")
    p.add_argument("--envs", type=int, default=32, help="environments run together")
    p.add_argument("--resolution", type=int, default=64, help="camera size (FE maps from depth)")
    p.add_argument("--keep-failed", action="store_true", help="also keep demos that fail")
    p.add_argument(
        "--fe-style",
        default=None,
        choices=FE_STYLE_NAMES,
        help="FE expert's path following: grid (aim 0.4 m along the grid path), "
        "smooth (straight lines up to 2 m, fewer zig-zags; docs/agent-v1.md) or stairs "
        "(grid, and it takes flights of stairs down and up: docs/benchmark.md); "
        "default: the benchmark's (v1 grid, v2 stairs)",
    )
    _benchmark(p, "the houses and episodes of the demos")


def _demo_stats(path: Path, check: bool) -> None:
    """`demos stats` / `demos check`: `api.demo_stats`, printed."""
    from pirlnav.api import demo_stats

    r = demo_stats(path, check=check)
    meta = r["meta"]
    if r["indexed"]:
        print(
            f"{path}: {meta['demos']} {meta['source']} demos of {meta['split']} "
            f"({meta.get('preset', '?')} houses, {len(meta['houses'])} houses)"
        )
        print(
            f"  steps {meta['steps']}, mean length {meta['mean_length']:.1f}, expert success "
            f"{100 * meta['expert_success_rate']:.1f}% of {meta['attempted_episodes']} episodes"
        )
    else:
        print(
            f"{path}: {meta['demos']} Habitat-Web demos in {meta['files']} file(s), "
            f"{r['scenes']} scenes"
        )
        print(f"  steps {meta['steps']}, mean length {meta['mean_length']:.1f}")
    if (n := r["lengths"]) is not None:
        print(
            f"  length min {n['min']}, median {n['median']}, max {n['max']}; "
            f"{n['over_limit']} demos over PIRLNav's limit (reference_replay > {n['limit']} "
            "entries: its loader drops them)"
        )
    print("  actions " + ", ".join(f"{k} {v:.1%}" for k, v in r["action_shares"].items()))
    print(
        f"  inflection coefficient {meta['inflection_coefficient']:.4f} "
        f"({meta['inflection_steps']} inflection steps)"
    )
    turns = r["turns"]
    print(
        f"  zig-zags (F, turn, F, opposite turn) {turns['zigzag_share']:.1%} of steps, "
        f"reversals (a turn undone at once) {turns['reversal_share']:.1%}"
    )
    if foreign := r["foreign_scenes"]:
        print(
            f"  not checked: {len(foreign)} scenes are not embedded houses (e.g. "
            f"{foreign[0]}), so the demos cannot be replayed here: success, SPL and "
            "poses are not verified; statistics come from the actions alone"
        )
    if check:
        print(
            f"  check: content/*.json.gz and index.npz agree on all {r['checked']} demos "
            "(keys, actions, poses, success)"
        )


def cmd_teleop(args) -> None:
    """Serve the browser page that records human (HD) demonstrations."""
    from pirlnav.api import check_port, serve_teleop, teleop

    check_port(args.port)  # before the episodes are read (or made)
    page = teleop(
        args.episodes,
        resolution=args.resolution,
        practice=args.practice,
        session_timeout=args.session_timeout,
        data_dir=args.data_dir,
        benchmark=args.benchmark,
    )
    for note in page.teleop.repaired:
        print(f"pirlnav teleop: repaired the journal: {note}", flush=True)
    print(
        f"pirlnav teleop: {len(page.teleop.keys)} episodes of {page.episodes}; "
        + ("practice, nothing recorded" if args.practice else f"demos -> {page.out}"),
        flush=True,
    )
    serve_teleop(page, args.host, args.port)


def _teleop_flags(p) -> None:
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to listen on (default "
        "127.0.0.1; any other prints an access token that every request needs). "
        "Only the page's own origin may send steps, and one server may record into "
        "a data folder at a time (README: what is protected)",
    )
    p.add_argument("--port", type=int, default=8765, help="port (default 8765; 0: any free)")
    p.add_argument("--resolution", type=int, default=256, help="egocentric view size (256)")
    p.add_argument(
        "--episodes",
        "--episodes-file",
        default=None,
        help="Habitat json.gz "
        "episodes of embedded houses (default DATA/episodes/BENCHMARK/S/teleop: "
        "train episodes of the demo houses, made if missing); demos go to "
        "DATA/demos/BENCHMARK/hd/PRESET/SPLIT",
    )
    p.add_argument(
        "--practice",
        action="store_true",
        help="show the top-down map and the path; nothing is recorded",
    )
    p.add_argument(
        "--session-timeout",
        type=float,
        default=1800.0,
        help="seconds a session may sit idle before its episode is given back (default 1800)",
    )
    _benchmark(p, "the default episodes")


def cmd_bc(args) -> None:
    """Behaviour cloning on a demo dataset into data/runs/NAME (resumable)."""
    from pirlnav.api import train_bc
    from pirlnav.policy.config import parse_overrides

    policy = {"policy": parse_overrides(args.policy_set)} if args.policy_set else {}
    cfg = config_from_args(args, **policy)  # else a --config file's policy fields, or none
    if cfg.encoder:
        cfg = replace(cfg, encoder=str(Path(cfg.encoder).resolve()))
    r = train_bc(
        args.demos,
        cfg,
        name=args.name,
        resume=args.resume,
        data_dir=args.data_dir,
        max_updates=args.max_updates,
    )
    print(f"bc: {r.steps} steps, loss {r.metrics.get('loss', float('nan')):.4f} -> {r.checkpoint}")


def _bc_flags(p) -> None:
    from pirlnav.learn.configs import BCConfig

    p.add_argument(
        "--demos",
        required=True,
        nargs="+",
        help="demo dataset folder (pirlnav demos); several are joined, e.g. the S and the M demos",
    )
    p.add_argument(
        "--policy-set",
        nargs="+",
        default=[],
        metavar="FIELD=VALUE",
        help="override fields of the policy preset (PolicyConfig), e.g. "
        "--policy-set image_size=96 cnn_stem=6, or cnn_channels=(32,64,128)",
    )
    _run_flags(p, "bc-SOURCE-POLICYPRESET, from the dataset's meta.json")
    add_config_flags(p, BCConfig, exclude=("policy",))
    p.add_argument("--preset", action=_Renamed, new="--policy-preset")


def cmd_dagger(args) -> None:
    """DAgger from a BC run: the learner drives train episodes, the FE expert labels them."""
    from pirlnav.api import train_dagger

    cfg = config_from_args(args)
    if not args.resume and not cfg.init:
        raise UsageError("dagger: give --from BC_RUN (a run folder or checkpoint), or --resume")
    if cfg.init:
        cfg = replace(cfg, init=str(Path(cfg.init).resolve()))
    r = train_dagger(
        cfg,
        episodes=args.episodes,
        house_preset=_check_preset(args.house_preset),
        houses=_positive("--houses", args.houses),
        name=args.name,
        resume=args.resume,
        data_dir=args.data_dir,
        max_updates=args.max_updates,
        benchmark=args.benchmark,
    )
    print(
        f"dagger: {r.steps} steps, loss {r.metrics.get('loss', float('nan')):.4f}, success of "
        f"the driven train episodes {r.metrics.get('train_success', float('nan')):.2f} -> "
        f"{r.checkpoint}"
    )


def _dagger_flags(p) -> None:
    from pirlnav.learn.configs import DaggerConfig

    p.add_argument(
        "--episodes",
        default=None,
        help="episode folder the learner drives "
        "(default DATA/episodes/BENCHMARK/PRESET/train, made if missing)",
    )
    _house_preset(p)
    p.add_argument(
        "--houses",
        type=int,
        default=400,
        help="train houses when the episodes are made (x 20 episodes)",
    )
    _benchmark(p, "the default episodes")
    _run_flags(p, "dagger-INIT")
    # the checkpoint brings the policy; DAgger drives episodes, it replays no demos
    add_config_flags(
        p,
        DaggerConfig,
        exclude=("policy_preset", "policy", "encoder", "shuffle_demos", "frame_cache"),
        choices={"fe_style": FE_STYLE_NAMES},
    )
    # no default of its own: a flag that sets a config field only when given (cli_flags.py)
    p.add_argument(
        "--init", dest="init", action=_Deprecated, new="--from", default=argparse.SUPPRESS
    )


def cmd_pretrain_encoder(args) -> None:
    """Self-supervised visual-encoder pretraining on frames of train-split houses."""
    from pirlnav.api import pretrain_encoder

    out, meta = pretrain_encoder(
        config_from_args(args), out=args.out, data_dir=args.data_dir, benchmark=args.benchmark
    )
    print(
        f"pretrain-encoder: {meta['steps']} steps on {meta['frames']} frames of "
        f"{meta['houses']} houses, loss {meta['final_loss']:.4f}, embedding std "
        f"{meta['final_std']:.4f} (spread ~{meta['std_if_spread']:.4f}, collapsed 0), "
        f"{meta['seconds']:.0f} s -> {out}"
    )


def _pretrain_encoder_flags(p) -> None:
    from pirlnav.learn.configs import PretrainConfig

    p.add_argument(
        "--out",
        default=None,
        help="encoder .pt (a .json of what made it is "
        "written beside it; default DATA/encoders/PRESET-HOUSEPRESET.pt)",
    )
    _benchmark(p, "the houses")
    add_config_flags(p, PretrainConfig)
    p.add_argument("--preset", action=_Renamed, new="--policy-preset")


def cmd_eval(args) -> None:
    """Evaluate an agent on a split: success, SPL, soft SPL, distance, per category, videos."""
    from pirlnav.api import evaluate

    _check_episodes_folder(args)
    r = evaluate(
        args.target,
        episodes=args.episodes,
        split=args.split,
        house_preset=args.house_preset,
        num_episodes=args.num_episodes,
        envs=args.envs,
        sample=args.sample,
        seed=args.seed,
        resolution=args.resolution,
        video=args.video,
        forward_steps=args.forward_steps,
        device=args.device,
        out=args.out,
        data_dir=args.data_dir,
        benchmark=args.benchmark,
        subset=args.subset,
    )
    print(r.summary.to_markdown(f"{args.target} on {r.house_preset}/{r.split}"))
    print(f"results in {r.path}")


def _eval_flags(p) -> None:
    p.add_argument(
        "target", help="agent: random, forward, oracle, a checkpoint .pt or a run folder"
    )
    p.add_argument("--sample", action="store_true", help="sample policy actions (default argmax)")
    p.add_argument(
        "--split",
        default="val",
        help="split to evaluate on (default val, not the demonstration split)",
    )
    _house_preset(p, "house preset of the split (S, M)")
    p.add_argument(
        "--episodes",
        "--episodes-file",
        dest="episodes",
        default=None,
        help="episode folder or json.gz (default "
        "DATA/episodes/BENCHMARK/PRESET/SPLIT, made if missing)",
    )
    p.add_argument(
        "--num-episodes",
        dest="num_episodes",
        type=int,
        default=None,
        help="evaluate N episodes (default all; which ones: --subset)",
    )
    p.add_argument(
        "--subset",
        default="first",
        choices=["first", "houses"],
        help="with --num-episodes: the first N of the file (first), or N spread "
        "over every house, categories balanced (houses)",
    )
    _benchmark(p, "the default episodes")
    _device(p)
    p.add_argument("--envs", type=int, default=16, help="environments run together")
    p.add_argument("--resolution", type=int, default=64, help="camera size")
    p.add_argument("--video", type=int, default=0, help="write K episode GIFs")
    p.add_argument("--seed", type=int, default=0, help="seed of stochastic agents")
    p.add_argument("--forward-steps", type=int, default=10, help="steps of the forward agent")
    p.add_argument("--out", default=None, help="output folder (default DATA/evals/NAME)")


def _check_episodes_folder(args) -> None:
    """`--episodes` names a folder (it once was eval's count: say so rather than 'missing')."""
    values = [args.episodes] if isinstance(args.episodes, str) else args.episodes or []
    for value in values:
        if value.isdigit() and not Path(value).exists():
            raise UsageError(
                f"--episodes is the episode folder (or json.gz); give a count "
                f"with --num-episodes {value}"
            )


def cmd_finetune(args) -> None:
    """RL finetuning of a BC checkpoint with a recipe (or PPO from scratch), resumable, DD-PPO
    under torchrun."""
    from pirlnav.api import finetune

    _check_episodes_folder(args)
    cfg = config_from_args(args)
    r = finetune(
        cfg,
        init=args.init,
        episodes=args.episodes,
        house_preset=args.house_preset,
        houses=args.houses,
        name=args.name,
        resume=args.resume,
        data_dir=args.data_dir,
        max_updates=args.max_updates,
        benchmark=args.benchmark,
    )
    if _is_main_rank():
        print(
            f"{cfg.recipe}: {r.steps} steps, training success "
            f"{r.metrics.get('success', float('nan')):.3f} -> {r.checkpoint}"
        )


def _finetune_flags(p, scratch: bool = False) -> None:
    """`finetune`'s flags, or `ppo`'s (`scratch`: no checkpoint, no recipe)."""
    from pirlnav.learn.configs import PPOConfig

    if scratch:
        p.set_defaults(init=None)
    else:
        p.add_argument(
            "--from",
            dest="init",
            default=None,
            help="BC checkpoint .pt or run folder to start from",
        )
    _house_preset(p, "house preset of the training episodes (S, M)")
    p.add_argument(
        "--episodes",
        "--episodes-file",
        dest="episodes",
        default=None,
        nargs="+",
        help="training episodes folder; several are joined (default "
        "DATA/episodes/BENCHMARK/PRESET/train, made if missing)",
    )
    p.add_argument(
        "--houses",
        type=int,
        default=50,
        help="houses of the default training episodes when they are made",
    )
    _benchmark(p, "the default training episodes")
    _run_flags(p, "RECIPE-CHECKPOINT")
    add_config_flags(
        p,
        PPOConfig,
        exclude=("recipe",) if scratch else (),
        fixed={"recipe": "scratch"} if scratch else None,
    )
    p.add_argument("--policy", action=_Renamed, new="--policy-preset")


def _ppo_flags(p) -> None:
    _finetune_flags(p, scratch=True)


def _is_main_rank() -> bool:
    return int(os.environ.get("RANK", "0")) == 0


def cmd_agreement(args) -> None:
    """Per-action accuracy and per-step agreement of a policy with the expert along demos."""
    from pirlnav.api import agreement

    out = agreement(
        args.target, args.demos, envs=args.envs, stairs=args.stairs, data_dir=args.data_dir
    )
    r = out["agreement"] if args.stairs else out
    print(
        f"{args.target} on {r['demos']} demos of {args.demos} ({r['steps']} steps): "
        f"agreement {100 * r['accuracy']:.1f}% (inflection steps "
        f"{100 * r['inflection_accuracy']:.1f}%, others {100 * r['other_accuracy']:.1f}%)"
    )
    for name, a in r["per_action"].items():
        print(f"  {name:<13} {a['steps']:>7} steps  {100 * a['accuracy']:5.1f}%")
    print(
        "  along the demo: "
        + ", ".join(
            f"{b['from']:.0%}-{b['to']:.0%} {100 * b['accuracy']:.1f}%" for b in r["along_demo"]
        )
    )
    print(
        f"  STOP probability {r['stop_probability_walking']:.4f} where the expert walks on, "
        f"{r['stop_probability_at_goal']:.3f} at its STOP; sampling, no early STOP along "
        f"the expert's path in {100 * r['no_early_stop']:.1f}% of demos"
    )
    if "distance_head" in r:
        print(
            "  goal-distance head, mean absolute error by true distance: "
            + ", ".join(
                f"{b['from']:g}-{b['to']:g} m {b['mae']:.2f} m ({b['steps']})"
                for b in r["distance_head"]
                if b["steps"]
            )
        )
    if args.stairs:
        _print_stairs_probe(out["stairs"])
    if args.out:
        from pirlnav.atomic import write_text_atomic

        write_text_atomic(Path(args.out), json.dumps(out, indent=1))
        print(f"-> {args.out}")


def _agreement_flags(p) -> None:
    p.add_argument("target", help="checkpoint .pt or run folder")
    p.add_argument("--demos", required=True, help="demo dataset folder")
    p.add_argument("--envs", type=int, default=16, help="environments replaying together")
    p.add_argument(
        "--stairs",
        action="store_true",
        help="also probe the demos that change "
        "storey: the policy's action shares, its agreement and its critic's value "
        "before, near, on and after the flight (M demos)",
    )
    p.add_argument("--out", default=None, help="also write the numbers as JSON")


def _print_stairs_probe(r: dict) -> None:
    short = {
        "STOP": "S",
        "MOVE_FORWARD": "F",
        "TURN_LEFT": "L",
        "TURN_RIGHT": "R",
        "LOOK_UP": "U",
        "LOOK_DOWN": "D",
    }
    print(f"stairs probe: {r['demos']} successful demos that change storey")
    print(
        f"  {'phase':<16} {'steps':>6} {'agree':>6} {'p(expert)':>9} {'value':>7} "
        f"{'steps left':>10}  policy / expert action shares"
    )
    for name, g in r["phases"].items():
        if not g["steps"]:
            continue
        mix = " ".join(
            f"{short[a]} {100 * g['policy'][a]:.0f}/{100 * g['expert'][a]:.0f}" for a in short
        )
        print(
            f"  {name:<16} {g['steps']:>6} {100 * g['agreement']:>5.1f}% "
            f"{g['p_expert_action']:>9.3f} {g['value']:>7.3f} {g['steps_left']:>10.1f}  {mix}"
        )
    print(
        "  on the flight, by share of the rise covered: "
        + ", ".join(
            f"{100 * b['from']:.0f}-{100 * b['to']:.0f}% value {b['value']:.3f} "
            f"P(F) {b['p_forward']:.2f} ({b['steps']})"
            for b in r["climb"]
            if b["steps"]
        )
    )


def cmd_plot(args) -> None:
    """Success, critic loss and learning rates against env steps for several runs (PNG)."""
    from pirlnav.api import plot_runs

    labels = args.labels.split(",") if args.labels else None
    out = plot_runs(args.runs, args.out, labels=labels)
    print(f"plot of {len(args.runs)} runs -> {out}")


def _plot_flags(p) -> None:
    p.add_argument("runs", nargs="+", help="run folders (with metrics.jsonl)")
    p.add_argument("--out", default="runs.png", help="PNG path (default runs.png)")
    p.add_argument("--labels", default=None, help="comma-separated legend labels")


def cmd_quickstart(args) -> None:
    """The main job: houses, FE demos, BC, PIRLNav finetuning, evaluation and a report."""
    from pirlnav.experiments.quickstart import quickstart

    quickstart(
        args.data_dir, args.scale, args.out, args.seed, plan=args.plan, benchmark=args.benchmark
    )


def _quickstart_flags(p) -> None:
    p.add_argument(
        "--scale",
        default="default",
        help="default (S houses; --plan estimates the time), large (S and M houses: twice "
        "the demos per preset, BC and RL trained on both, evaluated on each; "
        "docs/results.md) or tiny (for tests)",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed of BC and RL; the houses, "
        "episodes, demos and evaluations stay the same, so seeds pair over the "
        "same val and test episodes (default 0)",
    )
    p.add_argument(
        "--out",
        default=None,
        help="report folder (default DATA/runs/quickstart, "
        "or DATA/runs/quickstart-SCALE; -v1 added for benchmark v1, -seedN for a "
        "seed other than 0)",
    )
    p.add_argument("--plan", action="store_true", help=PLAN_HELP)
    _benchmark(p, "its houses, episodes and demos")


def cmd_reproduce(args) -> None:
    """One of the paper's experiments at a scale this machine can run, with a report."""
    from pirlnav.experiments.reproduce import reproduce

    reproduce(
        args.experiment,
        args.data_dir,
        args.scale,
        args.seeds,
        args.out,
        evals=args.evals,
        seed=args.seed,
        plan=args.plan,
        benchmark=args.benchmark,
        recipes=args.recipes.split(",") if args.recipes else None,
        demos=args.demos.split(",") if args.demos else None,
    )


def _reproduce_flags(p) -> None:
    p.add_argument(
        "experiment",
        help="table2 (RL-finetuning ablations and VPT), sources (SP "
        "vs FE demos), scaling (success against the number of demos), stairs (levers for "
        "the stairs against PIRLNav's finetuning, judged on M's cross-storey val episodes; "
        "needs M houses: --scale large) or failures "
        "(failure modes of the quickstart's policies; --scale picks which quickstart)",
    )
    p.add_argument(
        "--scale",
        default="default",
        help="tiny and tiny-sm (tests; -sm: S and M houses), small, default (the paper's BC "
        "without our semantic loss), "
        "strong (the quickstart's BC with the semantic loss) or large (the quickstart's "
        "large agent on S and M houses, 1M-step RL runs; it reuses the demos and BC of "
        "`quickstart --scale large` in the same data folder); for failures, which "
        "quickstart's evaluations. --plan estimates the time; docs/performance.md has "
        "what each took",
    )
    p.add_argument(
        "--seeds", type=int, default=None, help="RL seeds per method (default: the scale's)"
    )
    p.add_argument("--out", default=None, help="report folder (default DATA/reproduce/EXPERIMENT)")
    p.add_argument(
        "--recipes",
        default=None,
        help="table2: which recipes, comma-separated, pirlnav among them (default all: "
        "naive,critic-only,critic-decay,actor-warmup,vpt,pirlnav); NAME:N gives one recipe "
        "N seeds instead of --seeds (e.g. naive:7,critic-decay:3,pirlnav:7); fewer recipes "
        "or seeds leave time for more where a comparison needs them",
    )
    p.add_argument(
        "--demos",
        default=None,
        help="scaling: which demo counts, comma-separated (default the scale's, e.g. "
        "250,500,1000,1500 at strong; each at most the largest); fewer counts leave time for "
        "more seeds where a comparison needs them (e.g. --demos 500,1500 --seeds 5)",
    )
    p.add_argument(
        "--evals",
        nargs="*",
        default=None,
        help="failures: more evaluation folders beside the quickstart's BC and BC -> RL",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        help="failures: which quickstart seed's evaluations (the quickstart's --seed; default 0)",
    )
    p.add_argument("--plan", action="store_true", help=PLAN_HELP)
    _benchmark(p, "its houses, episodes and demos")


def cmd_failures(args) -> None:
    """Label every failed episode of evaluations with a failure mode; failures.json, .md, PNG."""
    from pirlnav.api import failures

    bodies = failures(args.evals, args.out, gifs=not args.no_gifs, data_dir=args.data_dir)
    for name, b in bodies.items():
        top = sorted(b["modes"].items(), key=lambda kv: -kv[1]["count"])
        print(
            f"{name}: {b['failed']} of {b['episodes']} episodes failed; "
            + ", ".join(f"{m} {v['count']}" for m, v in top if v["count"])
        )
    out = args.out or (args.evals[0] if len(args.evals) == 1 else "failures")
    print(f"report in {Path(out) / 'failures.md'}")


def _failures_flags(p) -> None:
    p.add_argument("evals", nargs="+", help="evaluation folders (pirlnav eval's output)")
    p.add_argument(
        "--out",
        default=None,
        help="report folder (default: the evaluation folder when one is given, else ./failures)",
    )
    p.add_argument("--no-gifs", action="store_true", help="skip the GIF of each mode")


def cmd_compare(args) -> None:
    """Arms of evaluations over seeds: mean ± 95% over seeds, paired vs the first arm."""
    from pirlnav.api import compare, compare_table
    from pirlnav.atomic import write_text_atomic

    arms = {}
    for spec in args.arm:
        name, sep, paths = spec.partition("=")
        if not sep or not name or not paths:
            raise UsageError(f"--arm {spec!r}: expected NAME=EVAL[,EVAL...]")
        if name in arms:
            raise UsageError(f"--arm {name}: given twice")
        arms[name] = [p for p in paths.split(",") if p]
    gains = []
    for spec in args.gain or []:
        to, sep, frm = spec.partition("=")
        if not sep or not to or not frm:
            raise UsageError(f"--gain {spec!r}: expected ARM=FROM_ARM (e.g. rl=bc)")
        gains.append((to, frm))
    result = compare(arms, gains)
    print(compare_table(result), end="")
    if args.json:
        write_text_atomic(Path(args.json), json.dumps(result, indent=1))
        print(f"-> {args.json}")


def _compare_flags(p) -> None:
    p.add_argument(
        "--arm",
        action="append",
        required=True,
        metavar="NAME=EVAL[,EVAL...]",
        help="an arm and its evaluations (eval folders, their results.json, or run "
        "folders with eval-val/), one per seed; repeat for each arm",
    )
    p.add_argument(
        "--gain",
        action="append",
        metavar="ARM=FROM_ARM",
        help="also the gain of ARM over FROM_ARM (e.g. rl=bc: BC -> RL minus its "
        "BC), paired over episodes, and each gain against the first --gain: "
        "whether RL gains more from one BC than from another; repeatable",
    )
    p.add_argument("--json", default=None, help="also write the numbers to this JSON file")


class _Renamed(argparse.Action):
    """An old spelling of a flag whose meaning changed: one line naming the new one, exit 2."""

    def __init__(self, option_strings, dest, new: str = "", **kwargs):
        super().__init__(option_strings, argparse.SUPPRESS, nargs="?", help=argparse.SUPPRESS)
        self.new = new

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"{parser.prog}: error: {option_string} is now {self.new}", file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT)


class _Deprecated(argparse.Action):
    """An old spelling of a flag that still works: it sets the new flag's value and prints one
    line naming the new spelling."""

    def __init__(self, option_strings, dest, new: str = "", **kwargs):
        super().__init__(option_strings, dest, help=argparse.SUPPRESS, **kwargs)
        self.new = new

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"{parser.prog}: note: {option_string} is now {self.new}", file=sys.stderr)
        setattr(namespace, self.dest, values)


def _house_preset(
    p, text: str = "house size preset: S (1 floor, 3-6 rooms) or M (1-2 floors, 5-10 rooms)"
) -> None:
    p.add_argument("--house-preset", default="S", help=text)
    p.add_argument("--preset", dest="house_preset", action=_Deprecated, new="--house-preset")


def _run_flags(p, default_name: str) -> None:
    """A training run's name, --resume, and the tests' --max-updates."""
    p.add_argument("--name", default=None, help=f"run name (default {default_name})")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the run from its last checkpoint: weights, optimiser, schedule "
        "(its own config.json; only --steps may change)",
    )
    p.add_argument("--max-updates", type=int, default=None, help=argparse.SUPPRESS)


def _benchmark(p, what: str = "the houses and episodes it makes") -> None:
    from pirlnav.task.benchmark import BENCHMARKS, DEFAULT_BENCHMARK

    p.add_argument(
        "--benchmark",
        default=DEFAULT_BENCHMARK,
        choices=list(BENCHMARKS),
        help=f"benchmark version of {what} (default {DEFAULT_BENCHMARK}; docs/benchmark.md)",
    )


def _device(p) -> None:
    from pirlnav.devices import DEVICE_CHOICES

    p.add_argument(
        "--device",
        default="auto",
        help=f"{DEVICE_CHOICES} (default auto: CUDA "
        "when available); the simulator renders on the CPU either way",
    )


COMMANDS = (
    ("houses", cmd_houses, _houses_flags, "generate a split's houses into the cache (data/houses)"),
    (
        "episodes",
        cmd_episodes,
        _episodes_flags,
        "sample ObjectNav episodes as Habitat's generators do "
        "and write Habitat json.gz, or `episodes stats DIR`: what a split holds",
    ),
    (
        "export-scene",
        cmd_export_scene,
        _export_scene_flags,
        "write a house as a habitat-sim scene: .glb, "
        ".semantic.glb, .semantic.txt (HM3D layout), stage and scene dataset configs",
    ),
    ("show", cmd_show, _show_flags, "draw an episode: egocentric views and a top-down map (PNG)"),
    (
        "demos",
        cmd_demos,
        _demos_flags,
        "generate expert demonstrations (resumable), or `demos stats PATH` / `demos check PATH`",
    ),
    (
        "teleop",
        cmd_teleop,
        _teleop_flags,
        "serve a browser page to record human (HD) demonstrations by keyboard, and its JSON API",
    ),
    (
        "bc",
        cmd_bc,
        _bc_flags,
        "behaviour cloning on demonstrations (inflection weighted, resumable)",
    ),
    (
        "dagger",
        cmd_dagger,
        _dagger_flags,
        "DAgger from a BC run: the policy drives train episodes "
        "and the FE expert labels every step it reaches; trains on those labels "
        "(resumable; docs/agent-v1.md)",
    ),
    (
        "compare",
        cmd_compare,
        _compare_flags,
        "compare evaluations of the same episodes, each arm one or "
        "more seeds: success per seed, mean with a 95%% interval over seeds, the "
        "difference against the first arm paired over episodes and over seeds (Welch's t: "
        "the one that counts how runs vary with their seed), per-category success",
    ),
    (
        "pretrain-encoder",
        cmd_pretrain_encoder,
        _pretrain_encoder_flags,
        "self-supervised pretraining (BYOL, no "
        "labels) of a policy preset's visual encoder on frames rendered from random poses "
        "in train-split houses; for `pirlnav bc --encoder`",
    ),
    (
        "eval",
        cmd_eval,
        _eval_flags,
        "evaluate an agent on a split (success, SPL, soft SPL, per "
        "category, 95%% CIs; JSON, Markdown, GIFs)",
    ),
    (
        "finetune",
        cmd_finetune,
        _finetune_flags,
        "RL-finetune a BC checkpoint with a recipe (pirlnav, naive, critic-only, "
        "critic-decay, actor-warmup, vpt); DD-PPO under torchrun",
    ),
    (
        "ppo",
        cmd_finetune,
        _ppo_flags,
        "PPO from scratch (the `scratch` recipe); DD-PPO under torchrun",
    ),
    (
        "agreement",
        cmd_agreement,
        _agreement_flags,
        "how a policy imitates its expert: per-action "
        "accuracy and agreement along demos, replayed with teacher forcing (use held-out "
        "demos, e.g. `pirlnav demos --split val`)",
    ),
    ("plot", cmd_plot, _plot_flags, "plot success, critic loss and learning rates of runs (PNG)"),
    (
        "failures",
        cmd_failures,
        _failures_flags,
        "label every failed episode of evaluations with a "
        "failure mode (paper section 7); failures.json, failures.md, a bar chart, GIFs",
    ),
    (
        "quickstart",
        cmd_quickstart,
        _quickstart_flags,
        "the main job: S houses, FE demos, BC, PIRLNav RL "
        "finetuning, evaluation on val and test and a report (cached stages: rerun to "
        "resume)",
    ),
    (
        "reproduce",
        cmd_reproduce,
        _reproduce_flags,
        "reproduce a paper experiment (table2, sources, "
        "scaling; and stairs, levers for the stairs) at a chosen scale, with a report beside "
        "the paper's numbers",
    ),
)
"""(name, function, flags, help) of every sub-command, in `pirlnav --help`'s order."""


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every sub-command (COMMANDS)."""
    parser = argparse.ArgumentParser(
        prog="pirlnav",
        description="PIRLNav on an embedded simulator of procedurally generated houses.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for name, func, flags, help_text in COMMANDS:
        # help is %-formatted by argparse, a description is not: one text for both
        p = sub.add_parser(name, help=help_text, description=help_text.replace("%%", "%"))
        p.add_argument(
            "--data-dir", default="data", help="root of houses/, episodes/, runs/ (default: ./data)"
        )
        flags(p)
        p.set_defaults(func=func)
    return parser


def main(argv: list[str] | None = None) -> None:
    """Entry point of the `pirlnav` console script."""
    args = build_parser().parse_args(argv)
    try:
        args.func(args)
    # Library validation raises ValueError subclasses (sizes, names, files); PIRLNAV_DEBUG=1
    # shows the traceback instead.
    except (ValueError, FileNotFoundError) as err:
        if os.environ.get("PIRLNAV_DEBUG"):
            raise
        print(f"pirlnav {args.command}: error: {err}", file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT) from None


if __name__ == "__main__":
    main()
