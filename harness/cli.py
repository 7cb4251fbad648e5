"""harness: score grasps and arm plans in MuJoCo under the SceneDiffuser protocols.

Dexterous-grasp benchmark (push tests of grasp files or TorchRL policies, a data engine
that makes training grasps) and Franka clutter benchmark (seeded scenes with IK problems
and OMPL expert paths; closed-loop execution of planners), with videos and reports.
Run `harness demo` for a first look; the documentation (docs/, `mkdocs serve`) has every command and number.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from harness.contract import InputError
from harness.errors import HarnessError, one_line
from harness.parallel import BACKENDS

EXIT_INPUT = 2
DEFAULT_PROTOCOL = "strict"  # harness.grasp.protocol.DEFAULT, without importing the grasp code here


def _params(pairs: list[str]) -> dict:
    out = {}
    for p in pairs:
        if "=" not in p:
            raise InputError(f"--param {p!r}: expected KEY=VALUE (VALUE in JSON, e.g. accel=1.0)")
        k, v = p.split("=", 1)
        try:
            out[k] = json.loads(v)
        except json.JSONDecodeError:
            out[k] = v
        if isinstance(out[k], list):
            out[k] = tuple(out[k])
    return out


def _backend(args):
    """The --backend flags as a ``harness.parallel.Backend``; Ray missing fails here, in one line.
    ``--backend warp`` is no pool: the local one (``_warp`` gives its physics)."""
    from harness.parallel import Backend

    if args.backend == "warp":
        if args.ray_address is not None or args.ray_task_size is not None:
            raise InputError("--ray-address and --ray-task-size are for --backend ray")
        return Backend()
    if getattr(args, "warp_device", None) is not None or getattr(args, "warp_worlds", None) is not None:
        raise InputError("--warp-device and --warp-worlds are for --backend warp")
    b = Backend(args.backend, args.ray_address, args.ray_task_size)
    b.check(args.workers)
    return b


def _warp(args):
    """``--backend warp``'s ``harness.warp.sim.WarpConfig``, or None; Warp missing fails in one line."""
    if args.backend != "warp":
        return None
    from harness.warp.sim import WarpConfig

    config = WarpConfig(device=args.warp_device or "cuda",
                        worlds=WarpConfig.worlds if args.warp_worlds is None else args.warp_worlds)
    config.check()
    return config


def _protocol(args):
    from harness.grasp.protocol import get_protocol

    try:
        return get_protocol(args.protocol, **_params(args.param))
    except TypeError as e:
        raise InputError(f"bad --param: {e}") from None


def cmd_grasp_eval(args) -> int:
    backend = _backend(args)
    warp = _warp(args)  # before any policy samples: Warp missing or no GPU fails at once
    from pathlib import Path

    from harness.grasp.evaluate import evaluate_file

    if (args.grasps is None) == (args.policy is None):
        raise InputError("give either a grasp file or --policy NAME (a registered generator) or module:factory")
    if args.policy:
        from harness.envs.modules import grasp_policy
        from harness.envs.score import grasps_from_policy
        from harness.sim.objects import object_names

        try:
            objects = list(object_names(args.objects))
        except ValueError as e:
            raise InputError(str(e)) from None
        options = _params(args.policy_param)
        source = args.policy + (f" {json.dumps(options, sort_keys=True)}" if options else "")  # a rerun must match
        args.grasps = grasps_from_policy(grasp_policy(args.policy, options), objects, args.n_per_object,
                                         Path(args.out) / "policy_grasps.npz", hand=args.hand or "shadow",
                                         source=source)
    summary = evaluate_file(args.grasps, args.out, _protocol(args), hand=args.hand,
                            workers=args.workers, stats=args.stats, progress=not args.quiet,
                            backend=backend, warp=warp)
    keys = ("n_grasps", "n_invalid", "n_unstable", "success_rate", "success_rate_pen_ok", "success_rate_within_sigma",
            "share_within_sigma", "diversity_rad", "penetration_mm_mean", "penetration_mm_mean_success",
            "self_penetration_mm_mean", "contact_links_mean", "contact_num_mean", "q1_mean", "tdg_mean", "dfc_mean",
            "qp_mean", "n_clamped", "clamped_rad_max")
    print(json.dumps({k: summary[k] for k in keys}, indent=2))
    print(f"wrote {args.out}/grasps.jsonl and {args.out}/summary.json", file=sys.stderr)
    return 0


def cmd_grasp_synth(args) -> int:
    backend = _backend(args)
    from harness.grasp.synth import synthesize
    from harness.sim.objects import expand_object_refs

    try:
        objects = expand_object_refs(args.objects)
    except ValueError as e:
        raise InputError(str(e)) from None
    if not (math.isfinite(args.object_scale) and args.object_scale > 0):
        raise InputError(f"--object-scale must be a finite number > 0, got {args.object_scale}")
    report = synthesize(objects, args.n_per_object, args.out, hand=args.hand, protocol=_protocol(args),
                        workers=args.workers, seed=args.seed, progress=not args.quiet,
                        object_scale=args.object_scale, backend=backend)
    print(json.dumps(report, indent=2))
    return 0


def _check_grasp_gen_flags(args) -> None:
    if not (math.isfinite(args.object_scale) and args.object_scale > 0):
        raise InputError(f"--object-scale must be a finite number > 0, got {args.object_scale}")
    if args.n_per_object < 1:
        raise InputError(f"--n-per-object must be at least 1, got {args.n_per_object}")
    if args.ddim and args.steps < 1:
        raise InputError(f"--steps must be at least 1, got {args.steps}")
    if args.steps != STEPS_DEFAULT and not args.ddim:
        raise InputError("--steps sets the DDIM steps: give --ddim with it (DDPM always takes all T steps)")
    for flag in ("guidance", "attraction", "self_penetration"):
        v = getattr(args, flag)
        if v is not None and not (math.isfinite(v) and v >= 0):
            raise InputError(f"--{flag.replace('_', '-')} must be a finite number >= 0, got {v}")
    if args.tta_steps is not None and args.tta_steps < 0:
        raise InputError(f"--tta-steps must be >= 0, got {args.tta_steps}")


STEPS_DEFAULT = 10
GEN_FLAGS = ("checkpoint", "train", "guidance", "attraction", "self_penetration", "penetration", "rank", "refine_steps",
             "tta_steps")  # each given one becomes the factory's keyword argument of the same name


def _generator_options(args) -> dict:
    """The generator factory's keyword arguments: the flags given, then each --param."""
    options = {f: getattr(args, f) for f in GEN_FLAGS if getattr(args, f) is not None}
    if args.ddim:
        options["ddim_steps"] = args.steps
    return {**options, **_params(args.param)}


def cmd_grasp_gen(args) -> int:
    from harness import registry
    from harness.grasp.generators import write_grasps
    from harness.sim.objects import expand_object_refs

    _check_grasp_gen_flags(args)
    try:
        objects = expand_object_refs(args.objects)
    except ValueError as e:
        raise InputError(str(e)) from None
    gen = registry.make("generator", args.generator, _generator_options(args))
    report = write_grasps(gen, objects, args.n_per_object, args.out, args.seed, args.object_scale)
    print(json.dumps(report, indent=2))
    return 0


def cmd_grasp_import(args) -> int:
    from harness.formats.importer import import_grasps

    report = import_grasps(args.format, args.sources, args.out, meshes=args.meshes,
                           tolerance_rad=args.limit_tolerance, stage=args.stage, progress=not args.quiet)
    print(json.dumps(report, indent=2))
    return 0


def cmd_grasp_export(args) -> int:
    from harness.formats.exporter import export_grasps

    report = export_grasps(args.format, args.grasps, args.out)
    print(json.dumps(report, indent=2))
    return 0


def cmd_clutter_make(args) -> int:
    backend = _backend(args)
    from harness.arm.dataset import make_dataset
    from harness.arm.problems import ProblemConfig, parse_mix

    try:
        problems = ProblemConfig(mix=parse_mix(args.problems)) if args.problems is not None else ProblemConfig()
    except ValueError as e:
        raise InputError(f"bad --problems: {e}") from None
    report = make_dataset(args.out, n_scenes=args.n_scenes, seed=args.seed, n_test=args.n_test,
                          trajectories_per_scene=args.trajectories_per_scene, workers=args.workers,
                          progress=not args.quiet, problem_config=problems, backend=backend)
    print(json.dumps(report, indent=2))
    return 0


def cmd_plan_eval(args) -> int:
    backend = _backend(args)
    warp = _warp(args)
    import dataclasses
    from pathlib import Path

    from harness.arm.evaluate import evaluate_planner
    from harness.arm.execute import ExecConfig

    params = _params(args.param)
    exec_keys = {f.name for f in dataclasses.fields(ExecConfig)}
    options = {k: v for k, v in params.items() if k not in exec_keys}  # the planner's own parameters
    if args.checkpoint is not None:
        options["checkpoint"] = str(Path(args.checkpoint).resolve())
    try:
        config = dataclasses.replace(ExecConfig(), **{k: v for k, v in params.items() if k in exec_keys})
    except TypeError as e:
        raise InputError(f"bad --param: {e}") from None
    if (args.planner is None) == (args.policy is None):
        raise InputError("give either --planner or --policy")
    s = evaluate_planner(args.planner or args.policy, args.scenes, args.split, args.out, config=config,
                         workers=args.workers, problems_per_scene=args.problems_per_scene,
                         progress=not args.quiet, planner_options=options, max_scenes=args.max_scenes,
                         backend=backend, warp=warp)
    keys = ("n_problems", "n_invalid", "n_unstable", "success_rate", "reach_rate", "mean_steps", "collision_rate",
            "penetrating_collision_rate", "self_collision_rate", "max_penetration_mm", "max_contact_force_n", "mean_path_length_rad",
            "final_ee_position_error_mm", "planning_time_ms_per_step")
    print(json.dumps({k: s[k] for k in keys}, indent=2))
    print(f"wrote {args.out}/plans.jsonl and {args.out}/summary.json", file=sys.stderr)
    return 0


def cmd_nav_make(args) -> int:
    backend = _backend(args)
    from harness.nav.dataset import make_dataset

    report = make_dataset(args.out, n_scenes=args.n_scenes, seed=args.seed, n_test=args.n_test,
                          trajectories_per_scene=args.trajectories_per_scene, workers=args.workers,
                          progress=not args.quiet, backend=backend)
    print(json.dumps(report, indent=2))
    return 0


def cmd_nav_eval(args) -> int:
    backend = _backend(args)
    import dataclasses
    from pathlib import Path

    from harness.nav.evaluate import evaluate_nav
    from harness.nav.execute import NavConfig

    params = _params(args.param)
    exec_keys = {f.name for f in dataclasses.fields(NavConfig)}
    options = {k: v for k, v in params.items() if k not in exec_keys}
    if args.checkpoint is not None:
        options["checkpoint"] = str(Path(args.checkpoint).resolve())
    try:
        config = dataclasses.replace(NavConfig(), **{k: v for k, v in params.items() if k in exec_keys})
    except TypeError as e:
        raise InputError(f"bad --param: {e}") from None
    s = evaluate_nav(args.planner, args.scenes, args.split, args.out, config=config, workers=args.workers,
                     problems_per_scene=args.problems_per_scene, progress=not args.quiet, planner_options=options,
                     max_scenes=args.max_scenes, backend=backend)
    keys = ("n_problems", "n_invalid", "n_unstable", "success_rate", "reach_rate", "spl", "mean_steps",
            "collision_rate", "max_penetration_mm", "mean_path_length_m", "mean_expert_length_m",
            "planning_time_ms_per_step")
    print(json.dumps({k: s[k] for k in keys}, indent=2))
    print(f"wrote {args.out}/episodes.jsonl and {args.out}/summary.json", file=sys.stderr)
    return 0


def _int_list(text: str) -> list[int]:
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise InputError(f"expected comma-separated integers, got {text!r}") from None


def cmd_render(args) -> int:
    from harness.sim.render import RenderError, check_gl

    try:
        check_gl()
        if args.what == "grasps":
            from harness.video import render_grasps

            if not args.grasps:
                raise InputError("render grasps needs a grasp file")
            path = render_grasps(args.grasps, _int_list(args.rows), args.out, _protocol(args), hand=args.hand,
                                 view=args.camera)
        else:
            from harness.video import render_nav, render_plans

            if not args.scenes:
                raise InputError(f"render {args.what} needs --scenes DIR")
            try:
                probs = [tuple(int(x) for x in p.split("/")) for p in args.problems.split(",")]
            except ValueError:
                raise InputError(f"--problems {args.problems!r}: expected SCENE/PROBLEM[,...], e.g. 3/0,7/2") from None
            nav_view = {"corner": "top", "top": "top", "perspective": "perspective"}
            if args.what == "nav":
                if args.camera not in nav_view:
                    raise InputError(f"render nav: --camera {args.camera} is an arm view; use top or perspective")
                path = render_nav(args.scenes, probs, args.planner, args.out, view=nav_view[args.camera])
            else:
                if args.camera == "perspective":
                    raise InputError("render plans: --camera perspective is a navigation view; use front, side, "
                                     "top or corner")
                path = render_plans(args.scenes, probs, args.planner, args.out, view=args.camera)
    except RenderError as e:
        raise InputError(str(e)) from None
    print(f"wrote {path}")
    return 0


def cmd_export_scene(args) -> int:
    from harness.export import VIEWER, export_clutter, export_grasp

    if (args.grasps is None) == (args.scenes is None):
        raise InputError("give either --grasps FILE --row I or --scenes DIR --scene K")
    if args.grasps is not None:
        path = export_grasp(args.grasps, args.row, args.out, _protocol(args), hand=args.hand)
    else:
        if args.scene is None:
            raise InputError("--scenes needs --scene K")
        path = export_clutter(args.scenes, args.scene, args.problem, args.out)
    print(f"wrote {path}; open it with: {VIEWER.format(path)}")
    return 0


def cmd_report(args) -> int:
    from harness.report import write_report

    md, page = write_report(args.dir)
    print(f"wrote {md} and {page}")
    return 0


def cmd_demo(args) -> int:
    from harness.demo import FULL, QUICK, run_demo

    report = run_demo(args.out, workers=args.workers, progress=not args.quiet, size=QUICK if args.quick else FULL)
    print(json.dumps(report, indent=2))
    return 0


def cmd_plugins(args) -> int:
    from harness import registry

    for kind in registry.GROUPS:
        for name, e in registry.registered(kind).items():
            print(f"{kind:11s} {name:24s} {e.target:48s} {e.origin}")
        for name, regs in registry.clashes(kind).items():
            for e in regs:
                print(f"{kind:11s} {name:24s} {e.target:48s} {e.origin}  (registered twice: name it by module:factory)")
    return 0


def cmd_objects(args) -> int:
    from harness.sim.objects import builtin_objects, builtin_split

    split = builtin_split()
    for name, obj in builtin_objects().items():
        which = next((k for k in ("test", "val", "novel", "train") if name in split[k]), "-")
        kinds = "+".join(p.kind for p in obj.parts)
        print(f"{name:16s} {which:5s} {kinds}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="harness", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)

    def backend_args(sp, warp: bool = False):
        sp.add_argument("--backend", choices=BACKENDS + (("warp",) if warp else ()), default="local",
                        help="local: a process pool here (default); ray: worker processes on a Ray cluster, the same rows "
                             '(pip install -e ".[ray]")' + ("; warp: MuJoCo Warp, many worlds at once on a GPU, float32 "
                                                           '(pip install -e ".[warp]"; docs/warp.md)' if warp else ""))
        if warp:
            sp.add_argument("--warp-device", default=None,
                            help="with --backend warp: cuda (default), cuda:N, or cpu (slow: for checks)")
            sp.add_argument("--warp-worlds", type=int, default=None,
                            help="with --backend warp: at most this many worlds per batch (default 4096)")
        sp.add_argument("--ray-address", default=None,
                        help="with --backend ray: the cluster to join (auto: the one `ray start` began here; "
                             "default: RAY_ADDRESS if set, else a new local instance with --workers CPUs)")
        sp.add_argument("--ray-task-size", type=int, default=None,
                        help="with --backend ray: inputs per Ray task (default: the command's own chunking)")

    def protocol_args(sp):
        sp.add_argument("--protocol", default=DEFAULT_PROTOCOL,
                        help="strict (default), scenediffuser or dexgraspbench (docs/protocols.md)")
        sp.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                        help="override one protocol parameter, e.g. --param accel=1.0 (repeatable)")
        sp.add_argument("--workers", type=int, default=1, help="parallel worker processes")
        sp.add_argument("--quiet", action="store_true", help="no progress bar")

    e = sub.add_parser("grasp-eval", help="score a grasp file under a push protocol",
                       description="Push-test every grasp of a file (or of a TorchRL policy's answers) in MuJoCo and write one row per grasp and a summary: success, penetration-capped success, success at sigma levels, diversity, penetration, self-penetration. Reruns into the same --out resume.")
    e.add_argument("grasps", nargs="?", default=None, help=".npz with qpos (N, 9+J) and object (N,)")
    e.add_argument("--policy", default=None, metavar="NAME",
                   help="score a policy instead of a file: a registered generator (`harness plugins`), or "
                        "module:factory returning a generator or a TensorDict module that answers GraspEnv observations")
    e.add_argument("--policy-param", action="append", default=[], metavar="KEY=VALUE",
                   help="with --policy: a keyword argument of its factory (VALUE in JSON), e.g. tta_steps=10 or "
                        "train=data/train.npz for copy; repeatable")
    e.add_argument("--objects", default="test", help="with --policy: a split (train, val, test, novel, train48, all) or names")
    e.add_argument("--n-per-object", type=int, default=8, help="with --policy: grasps asked per object")
    e.add_argument("--out", required=True, help="results directory (reruns resume)")
    e.add_argument("--hand", choices=["shadow", "panda-gripper"], default=None,
                   help="the hand of the grasps (default: the file's hand entry, else shadow)")
    e.add_argument("--stats", default="default",
                   help="joint mean/std JSON from grasp-synth for the sigma levels; default: the shipped "
                        "training stats of the hand; 'none' turns the sigma levels off")
    protocol_args(e)
    backend_args(e, warp=True)
    e.set_defaults(fn=cmd_grasp_eval)

    s = sub.add_parser("grasp-synth", help="data engine: sample grasps that pass the push test",
                       description="Make training grasps: sample hand placements on each object, close the fingers until they touch, keep those that pass the push test. Writes OUT (a grasp file grasp-eval reads) and OUT.stats.json; a killed run resumes.")
    s.add_argument("--objects", default="train48",
                   help="comma-separated, mixed freely: splits (train, val, test, novel, train48, all), built-in names, "
                        "mesh files (.obj/.stl/.ply) and directories of them; the default, the 48 original training "
                        "objects, is the run the shipped joint stats come from")
    s.add_argument("--object-scale", type=float, default=1.0, help="scale applied to mesh files (e.g. 0.001 for mm)")
    s.add_argument("--n-per-object", type=int, default=100, help="candidates per object")
    s.add_argument("--out", required=True, help="output .npz (stats go to OUT.stats.json)")
    s.add_argument("--hand", choices=["shadow", "panda-gripper"], default="shadow", help="the hand to make grasps for")
    s.add_argument("--seed", type=int, default=0, help="a built-in object's candidates come from (seed, its index), a mesh's from (seed, its bytes and scale)")
    protocol_args(s)
    backend_args(s)
    s.set_defaults(fn=cmd_grasp_synth)

    gg = sub.add_parser("grasp-gen", help="generate grasps with a trained generator or the copy baseline",
                        description="Sample grasps for objects with the SceneDiffuser diffusion model (guided by "
                        "penetration unless --guidance 0), the cVAE baseline (with --tta-steps, test-time "
                        "adaptation), or copy (the nearest training object's grasps, unchanged), into a grasp file "
                        "that grasp-eval scores unchanged.")
    gg.add_argument("--generator", default="diffusion", metavar="NAME",
                    help="a registered generator (diffusion, diffusion_no_guidance, cvae, cvae_tta, copy; "
                         "`harness plugins` lists them all) or module:factory")
    gg.add_argument("--checkpoint", default=None, help="diffusion or cvae: a checkpoint (default: the shipped one)")
    gg.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                    help="a keyword argument of the generator's factory (VALUE in JSON), e.g. refine_lr=0.002; "
                         "repeatable")
    gg.add_argument("--guidance", type=float, default=None,
                    help="diffusion: the guidance scale lambda (default: the shipped model's tuned value; 0 turns it off)")
    gg.add_argument("--steps", type=int, default=STEPS_DEFAULT, help="with --ddim: the number of DDIM steps")
    gg.add_argument("--ddim", action="store_true", help="diffusion: sample with DDIM instead of all T DDPM steps")
    gg.add_argument("--attraction", type=float, default=None,
                    help="diffusion, guided: weight of the fingertip surface-attraction term (not in the paper; "
                         "default: the shipped setting)")
    gg.add_argument("--self-penetration", type=float, default=None,
                    help="diffusion, guided: weight of the hand self-penetration term (not in the paper; "
                         "default: the shipped setting)")
    gg.add_argument("--penetration", choices=["exact", "cloud"], default=None,
                    help="diffusion (guidance, ranking, refinement) and cvae (test-time adaptation): measure the "
                         "hand's penetration in the object's point cloud with normals, the observation alone (cloud, "
                         "the default), or in its convex parts, the metric's own geometry (exact)")
    gg.add_argument("--rank", type=int, default=None,
                    help="diffusion: draw RANK times the grasps asked and keep the cheapest by the guidance cost "
                         "(default: the shipped setting; 1 keeps every draw)")
    gg.add_argument("--refine-steps", type=int, default=None,
                    help="diffusion: Adam steps on the guidance cost after sampling (default: the shipped setting)")
    gg.add_argument("--tta-steps", type=int, default=None,
                    help="cvae: test-time adaptation steps on the penetration cost (default: the generator's; "
                         "cvae 0, cvae_tta the tuned number)")
    gg.add_argument("--train", default=None, help="copy: the training grasp file to copy from")
    gg.add_argument("--objects", default="test", help="splits, built-in names, mesh files and directories, mixed")
    gg.add_argument("--object-scale", type=float, default=1.0, help="scale applied to mesh files")
    gg.add_argument("--n-per-object", type=int, default=64, help="grasps per object")
    gg.add_argument("--seed", type=int, default=0,
                    help="diffusion and cvae: object k of the list samples from (seed, k); copy: one generator "
                         "seeded with it picks the copied grasps of the whole list")
    gg.add_argument("--out", required=True, help="output grasp file (.npz)")
    gg.set_defaults(fn=cmd_grasp_gen)

    gi = sub.add_parser("grasp-import", help="convert DexGraspNet, MultiDex, DexGraspBench or BODex grasps to a grasp file",
                        description="Read the grasps of a dataset format into one grasp file that grasp-eval, export-scene "
                        "and render take unchanged: the hand root and joints in this harness's convention, the objects "
                        "as the dataset ships them (convex pieces are used as they are), joints within "
                        "--limit-tolerance of a limit clamped onto it (clamped_rad records how far); docs/datasets.md has the details.")
    gi.add_argument("--format", required=True, choices=["dexgraspnet", "multidex", "multidex-ur", "dexgraspbench", "bodex"],
                    help="the source format")
    gi.add_argument("sources", nargs="+", metavar="SRC", help="source files, or directories of them")
    gi.add_argument("--meshes", default=None, metavar="DIR", help="where the objects are (each format's default: docs/datasets.md)")
    gi.add_argument("--limit-tolerance", type=float, default=None, metavar="RAD",
                    help="joints at most this far past a limit are clamped onto it, farther ones make the row invalid "
                         "(default 0.3: docs/datasets.md)")
    gi.add_argument("--stage", default=None, choices=["grasp", "pregrasp", "squeeze"],
                    help="dexgraspbench and bodex: which stored stage to import (default grasp)")
    gi.add_argument("--out", required=True, help="output grasp file (.npz)")
    gi.add_argument("--quiet", action="store_true", help="no progress bar")
    gi.set_defaults(fn=cmd_grasp_import)

    ge = sub.add_parser("grasp-export", help="write a grasp file as DexGraspNet or DexGraspBench files",
                        description="Write the valid Shadow Hand rows of a grasp file, with their objects' convex pieces, "
                        "in DexGraspNet's layout (dataset/<code>.npy, meshdata/<code>/coacd/decomposed.obj) or "
                        "DexGraspBench's (graspdata/<code>/scaleXXX_pose000/<k>.npy, object/<code>/urdf/meshes).")
    ge.add_argument("--format", required=True, choices=["dexgraspnet", "dexgraspbench"], help="the format to write")
    ge.add_argument("grasps", help="a grasp file (.npz)")
    ge.add_argument("--out", required=True, help="output directory")
    ge.set_defaults(fn=cmd_grasp_export)

    c = sub.add_parser("clutter-make", help="Franka clutter dataset: scenes, IK problems, OMPL trajectories",
                       description="Make seeded tabletop scenes for the Franka Panda, start/goal problems solved by mink IK, and an OMPL expert path for each, with a train/test split. The same seed gives the same files; a killed run resumes.")
    c.add_argument("--n-scenes", type=int, default=200, help="number of scenes (the paper: 200)")
    c.add_argument("--n-test", type=int, default=None,
                   help="scenes in the test split (default: a fifth of --n-scenes, rounded; 40 of 200)")
    c.add_argument("--seed", type=int, default=0, help="scene i of seed s is the same on every machine")
    c.add_argument("--trajectories-per-scene", type=int, default=50,
                   help="solved problems per scene, each with an expert trajectory")
    c.add_argument("--problems", default=None, metavar="FAMILY[:W],...",
                   help="problem families and their weights: open (both poses above the clutter), beside, between, "
                        "across (among the obstacles); default: the benchmark's mix")
    c.add_argument("--out", required=True, help="dataset directory (reruns resume)")
    c.add_argument("--workers", type=int, default=1, help="parallel worker processes")
    c.add_argument("--quiet", action="store_true", help="no progress bar")
    backend_args(c)
    c.set_defaults(fn=cmd_clutter_make)

    pe = sub.add_parser("plan-eval", help="score a planner by closed-loop execution",
                        description="Run a planner (a registered name, module:factory, or a TensorDict policy) on every problem of a split in closed loop and write one row per problem and a summary: success (reached, no collision), reach rate, collisions, steps, path length. Reruns resume.")
    pe.add_argument("--planner", default=None,
                    help="a registered planner (l2, goal, ompl, replay, diffusion, diffusion_no_guidance, bc; "
                         "`harness plugins` lists them all) or module:factory")
    pe.add_argument("--checkpoint", default=None, help="diffusion/bc: a checkpoint other than the shipped one")
    pe.add_argument("--policy", default=None, metavar="MODULE:FACTORY",
                    help="module:factory returning a TensorDict module honouring the FrankaClutterEnv keys "
                         "(harness.contract); the same as --planner")
    pe.add_argument("--scenes", required=True, help="dataset directory from clutter-make")
    pe.add_argument("--split", default="test", help="train, test or all")
    pe.add_argument("--out", required=True, help="results directory (reruns resume)")
    pe.add_argument("--problems-per-scene", type=int, default=None, help="first N problems of each scene")
    pe.add_argument("--max-scenes", type=int, default=None, help="first N scenes of the split only")
    pe.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                    help="an execution parameter (e.g. max_steps=300) or a learned planner's (e.g. "
                         "fixed_frames=15, planning_scale=0.2, ddim_steps=10); repeatable")
    pe.add_argument("--workers", type=int, default=1, help="parallel worker processes")
    pe.add_argument("--quiet", action="store_true", help="no progress bar")
    backend_args(pe, warp=True)
    pe.set_defaults(fn=cmd_plan_eval)

    nm = sub.add_parser("nav-make", help="navigation dataset: furnished floor plans, occupancy grids, expert paths",
                        description="Make seeded furnished floor plans of one to four rooms (walls, doorways, beds, "
                        "sofas, shelves, tables, chairs, clutter) for a cylinder robot of radius 0.08 m: MJCF, a "
                        "32,768-point cloud, an occupancy grid with the robot-radius inflation, and shortest-path "
                        "expert trajectories refined to 0.08 m steps, with a train/test split. The same seed gives "
                        "the same files; a killed run resumes.")
    nm.add_argument("--n-scenes", type=int, default=61, help="number of scenes (the paper: 61)")
    nm.add_argument("--n-test", type=int, default=15, help="scenes in the test split (the paper: 15)")
    nm.add_argument("--seed", type=int, default=0, help="scene i of seed s is the same on every machine")
    nm.add_argument("--trajectories-per-scene", type=int, default=100, help="expert trajectories per scene")
    nm.add_argument("--out", required=True, help="dataset directory (reruns resume)")
    nm.add_argument("--workers", type=int, default=1, help="parallel worker processes")
    nm.add_argument("--quiet", action="store_true", help="no progress bar")
    backend_args(nm)
    nm.set_defaults(fn=cmd_nav_make)

    ne = sub.add_parser("nav-eval", help="score a navigation planner by closed-loop execution",
                        description="Run a navigation planner (a registered name or module:factory) on every "
                        "problem of a split in closed loop, and write one row per problem and a summary: success "
                        "(within 0.1 m of the target in 150 steps, no contact), reach rate, SPL, collisions, steps, "
                        "path length, planning time. Reruns resume.")
    ne.add_argument("--planner", required=True,
                    help="a registered navigation planner (l2, astar, replay, diffusion, bc; `harness plugins` "
                         "lists them all, kind nav_planner) or module:factory")
    ne.add_argument("--checkpoint", default=None, help="a learned planner: a checkpoint other than the shipped one")
    ne.add_argument("--scenes", required=True, help="dataset directory from nav-make")
    ne.add_argument("--split", default="test", help="train, test or all")
    ne.add_argument("--out", required=True, help="results directory (reruns resume)")
    ne.add_argument("--problems-per-scene", type=int, default=None, help="first N problems of each scene")
    ne.add_argument("--max-scenes", type=int, default=None, help="first N scenes of the split only")
    ne.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                    help="an execution parameter (e.g. max_steps=150) or the planner's (e.g. fixed_frames=15); "
                         "repeatable")
    ne.add_argument("--workers", type=int, default=1, help="parallel worker processes")
    ne.add_argument("--quiet", action="store_true", help="no progress bar")
    backend_args(ne)
    ne.set_defaults(fn=cmd_nav_eval)

    r = sub.add_parser("render", help="off-screen video of push tests, plan executions or navigation (MP4 or GIF)",
                       description="Render the push test of chosen grasp rows, or the closed-loop execution of chosen arm or navigation problems, to an MP4 or GIF (needs libosmesa6, or EGL).")
    r.add_argument("what", choices=["grasps", "plans", "nav"],
                   help="push tests of a grasp file, arm plan executions (clutter-make data) or navigation "
                        "episodes (nav-make data)")
    r.add_argument("grasps", nargs="?", default=None, help="grasps: the grasp file")
    r.add_argument("--rows", default="0", help="grasps: comma-separated row indices")
    r.add_argument("--hand", choices=["shadow", "panda-gripper"], default=None, help="grasps: the hand (default: the file's)")
    r.add_argument("--scenes", default=None, help="plans, nav: dataset directory")
    r.add_argument("--problems", default="0/0", help="plans, nav: SCENE/PROBLEM[,...]")
    r.add_argument("--planner", default="l2", help="plans, nav: a registered planner (of the task's kind) or module:factory")
    r.add_argument("--camera", default="corner", choices=["front", "side", "top", "corner", "perspective"],
                   help="view point (nav: top, the default, or perspective)")
    r.add_argument("--out", required=True, help="video file, .mp4 or .gif")
    protocol_args(r)
    r.set_defaults(fn=cmd_render)

    x = sub.add_parser("export-scene", help="write one scene as a self-contained MJCF to open in MuJoCo's viewer",
                       description="Write a grasp row's scene (the hand at the grasp, in the state its push test "
                       "starts in) or a clutter problem's scene (keyframes start and goal) as OUT/scene.xml with its "
                       "meshes in OUT/assets; open it with: python -m mujoco.viewer --mjcf OUT/scene.xml")
    x.add_argument("--grasps", default=None, help="a grasp file")
    x.add_argument("--row", type=int, default=0, help="with --grasps: the row")
    x.add_argument("--hand", choices=["shadow", "panda-gripper"], default=None, help="with --grasps: the hand (default: the file's)")
    x.add_argument("--protocol", default=DEFAULT_PROTOCOL, help="with --grasps: whose closing sets the keyframe")
    x.add_argument("--param", action="append", default=[], metavar="KEY=VALUE", help="override a protocol parameter")
    x.add_argument("--scenes", default=None, help="a clutter-make dataset")
    x.add_argument("--scene", type=int, default=None, help="with --scenes: the scene id")
    x.add_argument("--problem", type=int, default=0, help="with --scenes: the problem whose start and goal to key")
    x.add_argument("--out", required=True, help="output folder")
    x.set_defaults(fn=cmd_export_scene)

    rp = sub.add_parser("report", help="Markdown + HTML report with plots from a results directory",
                        description="Collect every summary.json under DIR into report.md and report.html, with plots and video thumbnails.")
    rp.add_argument("dir", help="a results directory (e.g. the demo's)")
    rp.set_defaults(fn=cmd_report)

    dm = sub.add_parser("demo", help="first look: score data-engine grasps, the l2/ompl planners and the navigation planners on built-in "
                                     "data, render a push test, a plan and a navigation episode, write a report (about 3 min on 2 cores; --quick: about 1 min)",
                        description="A first look, on built-in data with nothing downloaded: make data-engine grasps "
                        "on three test objects and score them, make a small clutter set and score the l2 and ompl "
                        "planners on it, make a small navigation set and score the l2 and A* planners and the learned "
                        "ones on it, render one push test, one plan and one navigation episode (skipped with a note "
                        "when no GL library loads), and write OUT/report.html. Reruns resume.")
    dm.add_argument("--out", default="results/demo", help="results directory (reruns resume)")
    dm.add_argument("--workers", type=int, default=2, help="parallel worker processes")
    dm.add_argument("--quick", action="store_true",
                    help="the same steps on one object, two grasps per generator and two scenes (seconds, not minutes; "
                         "what the test suite runs)")
    dm.add_argument("--quiet", action="store_true", help="no progress bars")
    dm.set_defaults(fn=cmd_demo)

    pl = sub.add_parser("plugins", help="list the registered planners and grasp generators, and where each comes from",
                        description="List every planner, grasp generator and navigation planner a name resolves to: "
                        "harness's built-in ones and the entry points (groups harness.planners, harness.generators "
                        "and harness.nav_planners) of every installed package, this project's learned models among "
                        "them. Columns: kind, name, module:factory, origin.")
    pl.set_defaults(fn=cmd_plugins)

    o = sub.add_parser("objects", help="list the built-in objects and their split",
                       description="List the built-in objects: name, split (train, val, test, novel, or - for a novel candidate the split left out) and their convex parts.")
    o.set_defaults(fn=cmd_objects)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.fn(args)
    except (HarnessError, ValueError) as e:
        print(f"harness {args.cmd}: error: {one_line(e)}", file=sys.stderr)
        return EXIT_INPUT


if __name__ == "__main__":
    sys.exit(main())
