"""``harness report DIR``: a Markdown and an HTML report of a results directory.

It finds every ``summary.json`` under DIR (grasp-eval and plan-eval outputs, at any
depth up to 3) and every video, and writes ``DIR/report.md``, ``DIR/report.html``
(images inline) and the plots in ``DIR/report_assets/``: summary tables, success per
object or per scene, the penetration-depth histogram, the distribution of steps to
success, and video thumbnails.
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path

import numpy as np


def _rows(path: Path) -> list[dict]:
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()] if path.exists() else []


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return "—" if v is None else str(v)


def _plot_bar(names, values, title, ylabel, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(4, 0.35 * len(names) + 2), 3))
    ax.bar(range(len(names)), values, color="#4a7fb5")
    ax.set_xticks(range(len(names)), names, rotation=60, ha="right", fontsize=7)
    ax.set_ylim(0, 1.05)
    ax.set_title(title)
    ax.set_ylabel(ylabel)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _plot_hist(values, title, xlabel, path: Path, bins=30) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3))
    ax.hist(values, bins=bins, color="#c9743a")
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("count")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _thumbnail(video: Path, path: Path) -> Path | None:
    import imageio.v2 as imageio

    try:
        kw = {"format": "FFMPEG"} if video.suffix.lower() == ".mp4" else {}
        frames = [f for f in imageio.get_reader(video, **kw).iter_data()]
    except Exception:  # noqa: BLE001 - an unreadable video gets no thumbnail
        return None
    if not frames:
        return None
    imageio.imwrite(path, np.concatenate([frames[0], frames[len(frames) // 2], frames[-1]], axis=1))
    return path


GRASP_KEYS = ("n_grasps", "n_invalid", "n_unstable", "success_rate", "success_rate_pen_ok", "success_rate_pen_3mm",
              "diversity_rad",
              "penetration_mm_mean", "penetration_mm_mean_success", "self_penetration_mm_mean", "contact_links_mean")
COMPARE_KEYS = ("n_grasps", "success_rate", "success_rate_pen_ok", "success_rate_pen_3mm", "penetration_mm_mean",
                "diversity_rad")
PLAN_COMPARE_KEYS = ("n_problems", "success_rate", "reach_rate", "mean_steps", "collision_rate", "max_penetration_mm",
                     "mean_path_length_rad", "planning_time_ms_per_step")
PLAN_KEYS = ("n_problems", "n_invalid", "n_unstable", "success_rate", "reach_rate", "mean_steps",
             "collision_rate", "penetrating_collision_rate", "self_collision_rate", "max_penetration_mm", "max_contact_force_n",
             "mean_path_length_rad", "final_ee_position_error_mm", "planning_time_ms_per_step")
NAV_KEYS = ("n_problems", "n_invalid", "n_unstable", "success_rate", "reach_rate", "spl", "mean_steps", "collision_rate",
            "max_penetration_mm", "mean_path_length_m", "mean_expert_length_m", "planning_time_ms_per_step")


def _is_nav(s: dict) -> bool:
    return "n_problems" in s and "spl" in s


def write_report(directory: str | Path) -> tuple[Path, Path]:
    root = Path(directory)
    if not root.is_dir():
        raise ValueError(f"results directory {str(root)!r} does not exist")
    summaries = sorted(p for p in root.glob("**/summary.json") if len(p.relative_to(root).parts) <= 4)
    if not summaries:
        raise ValueError(f"{root} holds no summary.json (run grasp-eval or plan-eval into it first)")
    assets = root / "report_assets"
    assets.mkdir(exist_ok=True)
    blocks: list[tuple[str, object]] = [("h1", f"Results: {root.name}")]
    grasp_runs = [(p.parent.relative_to(root).as_posix() or ".", json.loads(p.read_text())) for p in summaries]
    grasp_runs = [(rel, s) for rel, s in grasp_runs if "n_grasps" in s]
    if len(grasp_runs) > 1:
        blocks.append(("h2", "Grasp sources compared"))
        blocks.append(("grid", (COMPARE_KEYS, [(rel, [_fmt(s.get(k)) for k in COMPARE_KEYS]) for rel, s in grasp_runs])))
    plan_runs = [(p.parent.relative_to(root).as_posix() or ".", json.loads(p.read_text())) for p in summaries]
    nav_runs = [(rel, s) for rel, s in plan_runs if _is_nav(s)]
    plan_runs = [(rel, s) for rel, s in plan_runs if "n_problems" in s and not _is_nav(s)]
    if len(plan_runs) > 1:
        blocks.append(("h2", "Planners compared"))
        blocks.append(("grid", (PLAN_COMPARE_KEYS, [(rel, [_fmt(s.get(k)) for k in PLAN_COMPARE_KEYS])
                                                    for rel, s in plan_runs])))
    if len(nav_runs) > 1:
        blocks.append(("h2", "Navigation planners compared"))
        blocks.append(("grid", (NAV_KEYS[3:], [(rel, [_fmt(s.get(k)) for k in NAV_KEYS[3:]]) for rel, s in nav_runs])))
    for s_path in summaries:
        s = json.loads(s_path.read_text())
        rel = s_path.parent.relative_to(root).as_posix() or "."
        tag = rel.replace("/", "_").strip(".") or "root"
        if "n_grasps" in s:
            blocks.append(("h2", f"Grasps: {rel} (hand {s.get('hand')}, protocol {s.get('protocol', {}).get('name')})"))
            table = [(k, _fmt(s.get(k))) for k in GRASP_KEYS]
            for key in ("success_rate_within_sigma", "share_within_sigma", "share_success_within_sigma"):
                table += [(f"{key}[{k}]", _fmt(v)) for k, v in s[key].items() if k != "all"]
            blocks.append(("table", table))
            per = s["per_object"]
            blocks.append(("img", _plot_bar(list(per), [v["success_rate"] for v in per.values()],
                                            "success per object", "success rate", assets / f"{tag}_success.png")))
            pen = [r["penetration_mm"] for r in _rows(s_path.parent / "grasps.jsonl") if r.get("penetration_mm") is not None]
            if pen:
                blocks.append(("img", _plot_hist(pen, "penetration depth at the grasp pose", "mm",
                                                 assets / f"{tag}_penetration.png")))
        elif _is_nav(s):
            blocks.append(("h2", f"Navigation: {rel} (planner {s.get('planner')}, split {s.get('split')})"))
            blocks.append(("table", [(k, _fmt(s.get(k))) for k in NAV_KEYS]))
            per = s["per_scene"]
            blocks.append(("img", _plot_bar([f"s{k}" for k in per], [v["success_rate"] for v in per.values()],
                                            "success (reached, no contact) per scene", "success rate",
                                            assets / f"{tag}_success.png")))
        elif "n_problems" in s:
            blocks.append(("h2", f"Plans: {rel} (planner {s.get('planner')}, split {s.get('split')})"))
            blocks.append(("table", [(k, _fmt(s.get(k))) for k in PLAN_KEYS]))
            per = s["per_scene"]
            blocks.append(("img", _plot_bar([f"s{k}" for k in per], [v["success_rate"] for v in per.values()],
                                            "success (reached, no collision) per scene", "success rate", assets / f"{tag}_success.png")))
            steps = [r["steps"] for r in _rows(s_path.parent / "plans.jsonl") if r["status"] == "reached"]
            if steps:
                blocks.append(("img", _plot_hist(steps, "planning steps to reach the goal", "steps",
                                                 assets / f"{tag}_steps.png")))
    videos = sorted(p for ext in ("mp4", "gif") for p in root.glob(f"**/*.{ext}"))
    if videos:
        blocks.append(("h2", "Videos"))
        for v in videos:
            thumb = _thumbnail(v, assets / f"thumb_{v.stem}.png")
            blocks.append(("video", (v.relative_to(root).as_posix(), thumb)))
    md, page = [], ["<html><head><meta charset='utf-8'><title>harness report</title>",
                    "<style>body{font-family:sans-serif;max-width:980px;margin:auto}"
                    "img{max-width:100%}table{border-collapse:collapse}td{border:1px solid #ccc;padding:2px 8px}</style></head><body>"]
    for kind, val in blocks:
        if kind in ("h1", "h2"):
            md.append(f"{'#' if kind == 'h1' else '##'} {val}\n")
            page.append(f"<{kind}>{html.escape(val)}</{kind}>")
        elif kind == "table":
            md += ["| metric | value |", "|---|---|"] + [f"| {k} | {v} |" for k, v in val] + [""]
            page.append("<table>" + "".join(f"<tr><td>{html.escape(k)}</td><td>{html.escape(v)}</td></tr>" for k, v in val) + "</table>")
        elif kind == "grid":
            keys, rows = val
            md += ["| results | " + " | ".join(keys) + " |", "|---" * (len(keys) + 1) + "|"]
            md += [f"| {rel} | " + " | ".join(cells) + " |" for rel, cells in rows] + [""]
            page.append("<table><tr><td>results</td>" + "".join(f"<td>{html.escape(k)}</td>" for k in keys) + "</tr>"
                        + "".join("<tr><td>" + html.escape(rel) + "</td>" + "".join(
                            f"<td>{html.escape(c)}</td>" for c in cells) + "</tr>" for rel, cells in rows) + "</table>")
        elif kind == "img":
            md.append(f"![{val.stem}]({val.relative_to(root).as_posix()})\n")
            page.append(f"<p><img src='data:image/png;base64,{base64.b64encode(val.read_bytes()).decode()}'/></p>")
        elif kind == "video":
            rel, thumb = val
            md.append(f"[{rel}]({rel})" + (f"\n\n![{rel}]({thumb.relative_to(root).as_posix()})\n" if thumb else "\n"))
            page.append(f"<p><a href='{html.escape(rel)}'>{html.escape(rel)}</a></p>")
            if thumb:
                page.append(f"<p><img src='data:image/png;base64,{base64.b64encode(thumb.read_bytes()).decode()}'/></p>")
    page.append("</body></html>")
    md_path, html_path = root / "report.md", root / "report.html"
    md_path.write_text("\n".join(md) + "\n")
    html_path.write_text("\n".join(page) + "\n")
    return md_path, html_path
