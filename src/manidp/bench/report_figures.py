"""The report's pictures and video links, drawn from a bench's results dict and its eval folders.

Per task (PNG files in the report folder, names `<figure>_<task>.png`):
- fig5: the BME entries over time, demonstrations against SPD-GMR, GMM-GMR and the GMM centres
  (from `table1.curves`);
- fig4_cone / fig4_section / fig4_slices: one 2x2 block of the BMEs in the SPD cone, all three
  blocks at unit trace (where the cone is the unit disk), and the ellipsoid slices over time;
- fig6: final against desired BMEs of DP and ManiDP, from the episode records in each method's
  `eval_dir` (needs the record fields `bme_final` and `bme_desired`, Mandel vectors; without
  them the figure is not drawn and the report says so);
- sweep: MSR (with Wilson intervals) and TCI against the guidance scale (from `tuning`).
Eval folders are only read, never written. Relative `eval_dir`s are taken from the report
folder first, else from the working directory.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import torch

from manidp.bench.report_tables import task_name
from manidp.eval.stats import wilson_interval
from manidp.spd.mandel import unmandel
from manidp.spd.riemann import distance_sq
from manidp.viz.bme_profile import plot_bme_profile
from manidp.viz.cone_section import plot_cone_sections
from manidp.viz.profiles import plot_ellipsoid_projections, plot_spd_cone
from manidp.viz.scale_sweep import plot_scale_sweep

VIDEO_SUFFIXES = (".mp4", ".webm", ".gif")


def resolve(path: str | None, out: Path) -> Path | None:
    """An eval/policy folder named in results: absolute, or relative to the report folder, or to
    the working directory."""
    if not path:
        return None
    p = Path(path)
    if p.is_absolute():
        return p
    return out / p if (out / p).exists() else p


def read_records(eval_dir: Path) -> list[dict[str, Any]]:
    """The complete JSON lines of eval_dir/episodes.jsonl (read only; a torn line is skipped)."""
    path = eval_dir / "episodes.jsonl"
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            rec = json.loads(line)
        except ValueError:
            continue
        if isinstance(rec, dict):
            rows.append(rec)
    return rows


def first_video(eval_dir: Path | None) -> Path | None:
    """The first video (by episode) of an evaluation: in its own videos/ or, for the bench's
    chunked evaluations, in its chunks' seeds_<a>-<b>/videos/."""
    if eval_dir is None or not eval_dir.is_dir():
        return None
    found = [*eval_dir.glob("videos/*"), *eval_dir.glob("seeds_*/videos/*")]
    videos = sorted((p for p in found if p.suffix in VIDEO_SUFFIXES), key=_episode_order)
    return videos[0] if videos else None


def _episode_order(path: Path) -> tuple[int, str]:
    """episode_<seed>.mp4 by seed (numerically), anything else after, by name."""
    match = re.fullmatch(r"episode_(\d+)", path.stem)
    return (int(match.group(1)), path.name) if match else (2**63, path.name)


def _padded(demos: list[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
    """(D, T_max) times and (D, T_max, 3, 3) BMEs, shorter demonstrations held at their last step."""
    n = max(len(d["t"]) for d in demos)
    pad = lambda a: np.concatenate([a, np.repeat(a[-1:], n - len(a), axis=0)])  # noqa: E731
    t = np.stack([pad(np.asarray(d["t"], float)) for d in demos])
    return t, np.stack([pad(np.asarray(d["bme"], float)) for d in demos])


def representative_block(x: np.ndarray) -> tuple[int, int]:
    """The 2x2 block (i, j) whose entries vary most over the demonstrations, relative to its size."""
    best, score = (0, 1), -1.0
    for i, j in ((0, 1), (0, 2), (1, 2)):
        entries = np.stack([x[..., i, i], x[..., j, j], x[..., i, j]], -1).reshape(-1, 3)
        s = float(entries.std(0).sum() / max(float((entries[:, 0] + entries[:, 1]).mean()), 1e-300))
        if s > score:
            best, score = (i, j), s
    return best


def profile_figures(task: str, curves: dict[str, Any], out: Path, kind: str) -> list[tuple[str, str]]:
    """Fig. 5 and Fig. 4 pictures of one task's Table I curves; returns (file name, caption)."""
    demos = curves["demos"]
    t_q = np.asarray(curves["t"], float)
    profiles = {name: np.asarray(v, float) for name, v in curves["profiles"].items()}
    centres = (np.asarray(curves["centres"]["t"], float), np.asarray(curves["centres"]["bme"], float))
    label = f"{task_name(task)} ({kind.upper()})"
    pics = []
    name = f"fig5_{task}.png"
    plot_bme_profile(
        [np.asarray(d["t"], float) for d in demos],
        [np.asarray(d["bme"], float) for d in demos],
        t_q,
        profiles,
        out / name,
        centres=centres,
        title=f"{label}: expert BME entries over time, {len(demos)} demonstrations",
    )
    caption = f"Fig. 5 (like the paper's): {label} BMEs of the demonstrations (grey), the SPD-GMR"
    pics.append((name, caption + " and GMM-GMR profiles and the SPD-GMM centres"))
    t_d, x_d = _padded(demos)
    block = representative_block(x_d)
    axes = "xyz"[block[0]] + "xyz"[block[1]]
    name = f"fig4_cone_{task}.png"
    plot_spd_cone(x_d, profiles, out / name, block=block, title=f"{label}: {axes} block in the SPD cone")
    caption = f"Fig. 4 (like the paper's): the {axes} 2x2 block of every BME as a point of the SPD cone"
    pics.append((name, caption + " (boundary surface); a curve leaving the cone is not an ellipsoid"))
    name = f"fig4_section_{task}.png"
    plot_cone_sections(
        x_d, profiles, out / name, title=f"{label}: BMEs in the SPD cone at unit trace (dot: start)"
    )
    caption = f"{label}: each 2x2 block at unit trace, where the SPD cone is the unit disk (edge: a flat"
    pics.append(
        (name, caption + " ellipse; outside: no ellipse); shape and tilt of the slices, size factored out")
    )
    name = f"fig4_slices_{task}.png"
    plot_ellipsoid_projections(t_d, x_d, t_q, profiles, out / name, title=f"{label}: ellipsoid slices")
    pics.append((name, f"{label}: xy, xz and yz slices of the BMEs along the task (demonstrations grey)"))
    return pics


def fig6_data(methods: dict[str, Any], out: Path) -> tuple[dict[str, Any] | None, str]:
    """Final/desired BMEs of DP and ManiDP from their records, or None and the reason.

    The records hold `bme_final` (the BME at the last step) and `bme_desired` (the profile's GMR
    mean at that step's time), Mandel vectors (6,). DP evaluated without a profile has no desired
    BME: it takes ManiDP's, the same profile at the same time (every episode of a task has the
    same length)."""
    records_of = {}
    for m, label in (("manidp", "ManiDP"), ("dp", "DP")):
        entry = methods.get(m)
        if not entry:
            return None, f"{label} was not run"
        eval_dir = resolve(entry.get("eval_dir"), out)
        records = read_records(eval_dir) if eval_dir else []
        if not records:
            return None, f"no episode records of {label} (eval_dir {entry.get('eval_dir')!r})"
        if any(r.get("bme_final") is None for r in records):
            return None, (
                f"the episode records of {label} in {eval_dir} have no bme_final field (written by "
                "manidp eval since the task figures; evaluate again to draw this figure)"
            )
        records_of[label] = records
    desired_of = {}
    for label, records in records_of.items():
        if all(r.get("bme_desired") is not None for r in records):
            desired_of[label] = unmandel(
                torch.tensor([r["bme_desired"] for r in records], dtype=torch.float64)
            )
    if "ManiDP" not in desired_of:
        return None, "the ManiDP records have no bme_desired (the profile's mean at the last step)"
    data = {}
    for label, records in records_of.items():
        final = unmandel(torch.tensor([r["bme_final"] for r in records], dtype=torch.float64))
        desired = desired_of.get(label, desired_of["ManiDP"][:1].expand(len(records), 3, 3))
        d2 = distance_sq(final, desired).numpy()
        data[label] = {
            "final": final.numpy(),
            "desired": desired.numpy(),
            "d2": d2,
            "success": [bool(r["success"]) for r in records],
        }
    return {"DP": data["DP"], "ManiDP": data["ManiDP"]}, ""


def sweep_figure(task: str, tuning: dict[str, Any], out: Path) -> tuple[str, str]:
    """The λ sweep picture of one task's tuning on validation seeds."""
    trials = int(tuning["val_trials"])
    intervals = [wilson_interval(int(k), trials) for k in tuning["val_successes"]]
    name = f"sweep_{task}.png"
    plot_scale_sweep(
        tuning["scales"],
        [ci.rate for ci in intervals],
        [(ci.low, ci.high) for ci in intervals],
        out / name,
        tci=tuning.get("val_tci"),
        # the paper's scales only: a grid setting's lambda is on another scale
        chosen=tuning.get("chosen") if tuning.get("chosen_setting", "paper") == "paper" else None,
        trials=trials,
        title=f"{task_name(task)}: ManiDP guidance scale on validation seeds",
    )
    tci = (
        " and mean TCI (orange)" if tuning.get("val_tci") is not None else " (no TCI per scale was recorded)"
    )
    return name, f"{task_name(task)}: validation MSR against λ{tci}; the dotted line is the chosen λ"
