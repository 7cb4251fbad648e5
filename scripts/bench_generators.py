"""Samples per second of the shipped generators on this CPU, measured in one process.

The guided diffusion sample is compared with the unguided one of the same model in the same
run (the machines are shared, so only the ratio carries over): each setting draws ``--n``
samples for each of ``--objects``, ``--repeats`` times, and the best time counts.

    python scripts/bench_generators.py [--objects box_04,union_03,convex_03] [--n 64] [--repeats 3] [--threads 1]
        [--checkpoint CKPT]

``--checkpoint`` times another diffusion checkpoint in place of the shipped one.
"""

from __future__ import annotations

import argparse
import time

import torch


def main() -> None:
    from policies.grasp.generate import CVAEGenerator, DiffusionGenerator
    from policies.shipped import default_checkpoint, guidance_settings, settings

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--objects", default="box_04,union_03,convex_03")
    ap.add_argument("--n", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--checkpoint", default=None, help="a diffusion checkpoint (default: the shipped one)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    objects = args.objects.split(",")
    diffusion, cvae = args.checkpoint or default_checkpoint("diffusion"), default_checkpoint("cvae")
    tuned = settings("diffusion")
    guide = guidance_settings()
    cloud = {**guide, "penetration": "cloud"}
    rows = {
        "diffusion, no guidance (100 DDPM steps)": DiffusionGenerator(diffusion),
        "diffusion, guided, exact parts (the metric's geometry)": DiffusionGenerator(diffusion, **{
            **guide, "penetration": "exact"}),
        "diffusion, guided, cloud penetration": DiffusionGenerator(diffusion, **cloud),
        "diffusion, shipped setting": DiffusionGenerator(diffusion, **tuned),
        "diffusion, guided, cloud, + refine 30 steps": DiffusionGenerator(diffusion, **{**cloud, "refine_steps": 30}),
        "diffusion, guided, cloud, + rank 2": DiffusionGenerator(diffusion, **{**cloud, "rank": 2}),
        "diffusion, no guidance, DDIM 10 steps": DiffusionGenerator(diffusion, ddim_steps=10),
        "diffusion, guided, cloud, DDIM 10 steps": DiffusionGenerator(diffusion, ddim_steps=10, **cloud),
        "cVAE": CVAEGenerator(cvae),
        "cVAE + TTA (shipped steps)": CVAEGenerator(cvae, **settings("cvae")),
    }
    rate = {}
    for name, gen in rows.items():
        gen.generate(objects[0], 4)  # warm-up
        best = float("inf")
        for _ in range(args.repeats):
            t = time.perf_counter()
            for k, o in enumerate(objects):
                gen.generate(o, args.n, seed=k)
            best = min(best, time.perf_counter() - t)
        rate[name] = args.n * len(objects) / best
    base = rate["diffusion, no guidance (100 DDPM steps)"]
    print(f"{args.n} samples x {len(objects)} objects, best of {args.repeats}, {args.threads} thread(s)\n")
    print("| generator | samples/s | cost per sample vs unguided diffusion |\n|---|---|---|")
    for name, r in rate.items():
        print(f"| {name} | {r:.1f} | {base / r:.2f}× |")


if __name__ == "__main__":
    main()
