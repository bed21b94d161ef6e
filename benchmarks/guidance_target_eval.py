"""Which profile should ManiDP's guidance follow? DP against ManiDP with each profile source, on seeds.

    python benchmarks/guidance_target_eval.py --dp DP_FOLDER --demos DEMOS --task box_lifting \\
        --kind bam --out runs/gt_box [--targets qpos:0 qpos:1 actions:0] [--episodes 40] \\
        [--seed-base 40000] [--workers 1] [--scale S]

For each target SOURCE:SHIFT an SPD-GMR profile is fitted to the best-TCI five demonstrations of
DEMOS (`load_profile_demos(..., source=SOURCE, shift=SHIFT)`), and the DP checkpoint is evaluated
with guidance on against it (λ = `--scale`, default GuidanceConfig's), and once without guidance
(DP), all on the same seeds (validation seeds 40000 and up by default: settings are chosen there,
never on the test seeds 30000 and up) and sampling noise. Every run measures its rollouts' BME
distance against one yardstick, the profile of the demonstrations' measured joints (qpos:0), so
the d^2 column compares like with like. Printed: MSR as successes / trials with its 95% Wilson
interval, the exact McNemar test against DP on the same seeds, mean d^2 to the yardstick, the
capped capacity TCI, the uncapped capacity margin and the normalised TCI over the push steps.
Each run's folder under --out is an ordinary `evaluate_policy` folder (resumable).
"""

from __future__ import annotations

import argparse
import functools
import json
from pathlib import Path

import torch

from manidp.data.expert_profile import fit_expert_profile, load_profile_demos
from manidp.eval import EvalConfig, evaluate_policy
from manidp.eval.policy_eval import load_records
from manidp.eval.stats import mcnemar_exact, wilson_interval
from manidp.learning import SPDGMM
from manidp.policies import load_policy
from manidp.utils.io import files_fingerprint, write_json_atomic

YARDSTICK = "qpos:0"


class Measured:
    """A policy with the yardstick profile attached for the evaluation's BME distance (only)."""

    def __init__(self, policy, yardstick: SPDGMM, name: str) -> None:
        self.policy, self.profile, self.name = policy, yardstick, name

    def reset(self) -> None:
        self.policy.reset()

    def select_action(self, obs, generator=None):
        return self.policy.select_action(obs, generator=generator)


def make(dp: str, profile: str | None, yardstick: str, name: str, scale: float | None) -> Measured:
    """Module level (picklable for worker processes): DP (profile None) or ManiDP against profile."""
    torch.set_num_threads(1)
    if profile is None:
        policy = load_policy(dp, guidance="off")
    else:
        changes = {} if scale is None else {"scale": scale}
        policy = load_policy(dp, guidance="on", profile=profile, **changes)
    return Measured(policy, SPDGMM.load(yardstick), name)


def separation(records: list[dict], key: str) -> dict[str, float | None]:
    """How well `key` tells successes from failures: its mean over each, and the AUC (probability
    that a random success scores higher than a random failure; ties count half; 0.5 = no signal)."""
    ok = [float(r[key]) for r in records if r["success"] and r.get(key) is not None]
    bad = [float(r[key]) for r in records if not r["success"] and r.get(key) is not None]
    if not ok or not bad:
        return {"success_mean": _mean(ok), "failure_mean": _mean(bad), "auc": None}
    wins = sum((a > b) + 0.5 * (a == b) for a in ok for b in bad)
    return {"success_mean": _mean(ok), "failure_mean": _mean(bad), "auc": wins / (len(ok) * len(bad))}


def _mean(v: list[float]) -> float | None:
    return sum(v) / len(v) if v else None


def _pm(mean_std: list[float | None]) -> str:
    m, s = mean_std
    return "n/a" if m is None else f"{m:.3f}±{s:.3f}"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--dp", required=True, help="the DP policy folder (DP and ManiDP share it)")
    parser.add_argument("--demos", required=True, help="the demonstrations the profiles are fitted to")
    parser.add_argument("--task", required=True)
    parser.add_argument("--kind", choices=("bam", "brm"), required=True)
    parser.add_argument("--robot", default="aloha")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--targets", nargs="+", default=["qpos:0", "qpos:1", "actions:0"])
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--seed-base", type=int, default=40_000)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--scale", type=float, default=None, help="guidance scale (default GuidanceConfig's)")
    parser.add_argument("--select", default="best-tci:5")
    args = parser.parse_args()
    torch.set_num_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)

    profiles: dict[str, Path] = {}
    fits = {}
    for target in dict.fromkeys([YARDSTICK, *args.targets]):
        source, _, shift = target.partition(":")
        path = args.out / f"profile_{source}{shift}.json"
        demos = load_profile_demos(
            args.demos, args.robot, args.kind, args.select, source=source, shift=int(shift or 0)
        )
        if not path.exists():
            fit_expert_profile(demos).save(path)
        profiles[target] = path
        fits[target] = [f.name for f in demos.files]

    fingerprint = files_fingerprint(sorted(p for p in Path(args.dp).iterdir() if p.is_file()))
    runs = [("dp", None)] + [(f"manidp-{t.replace(':', '')}", t) for t in args.targets]
    results = {}
    for name, target in runs:
        profile = None if target is None else str(profiles[target])
        cfg = EvalConfig(
            task=args.task,
            episodes=args.episodes,
            out=args.out / name,
            seed_base=args.seed_base,
            workers=args.workers,
            label=name,
            plot=False,
            policy_source={
                "policy_files_sha256": fingerprint,
                "profile_sha256": None if profile is None else files_fingerprint([profile]),
                "yardstick_sha256": files_fingerprint([profiles[YARDSTICK]]),
                "scale": args.scale,
            },
        )
        factory = functools.partial(make, args.dp, profile, str(profiles[YARDSTICK]), name, args.scale)
        summary = evaluate_policy(factory, cfg, progress=False)
        by_seed = {r["seed"]: r for r in load_records(cfg.out)}
        records = [by_seed[s] for s in cfg.seeds]
        results[name] = {
            "summary": summary,
            "success": [bool(r["success"]) for r in records],
            "records": records,
        }
        print(f"{name}: MSR {summary['msr']:.2f}", flush=True)

    dp_success = results["dp"]["success"]
    keys = ("tci", "capacity_margin", "capacity_margin_min", "tci_normalized", "bme_distance")
    pooled = [rec for r in results.values() for rec in r["records"]]
    separations = {k: separation(pooled, k) for k in keys}
    table = []
    for name, r in results.items():
        s = r["summary"]
        row = {
            "method": name,
            "msr": wilson_interval(s["successes"], s["episodes"]).to_dict(),
            "vs_dp": None if name == "dp" else mcnemar_exact(r["success"], dp_success).to_dict(),
            "d2_to_measured_profile": s["bme_distance_mean"],
            "tci_capacity": s["tci_mean"],
            "capacity_margin": [s["capacity_margin_mean"], s["capacity_margin_std"]],
            "capacity_margin_min": s["capacity_margin_min_mean"],
            "tci_normalized": [s["tci_normalized_mean"], s["tci_normalized_std"]],
            "pushing_episodes": s["pushing_episodes"],
            "separation": {k: separation(r["records"], k) for k in keys},
        }
        table.append(row)
    names = [n for n in results if n != "dp"]
    pairs = {
        f"{a} vs {b}": mcnemar_exact(results[a]["success"], results[b]["success"]).to_dict()
        for i, a in enumerate(names)
        for b in names[i + 1 :]
    }
    write_json_atomic(
        args.out / "guidance_target.json",
        {
            "task": args.task,
            "dp": args.dp,
            "demos": args.demos,
            "seeds": [args.seed_base, args.seed_base + args.episodes - 1],
            "scale": args.scale,
            "profile_episodes": fits,
            "rows": table,
            "separation_pooled": separations,
            "targets_paired": pairs,
        },
    )
    print(f"\n{args.task}, seeds {args.seed_base}..{args.seed_base + args.episodes - 1}")
    print("method            MSR (95% Wilson)        McNemar vs DP     d2    TCIcap  margin        TCInorm")
    for row in table:
        m, t = row["msr"], row["vs_dp"]
        test = "" if t is None else f"+{t['only_a']}/-{t['only_b']} p={t['p_value']:.3f}"
        cm, tn = (_pm(v) for v in (row["capacity_margin"], row["tci_normalized"]))
        print(
            f"{row['method']:16s}  {m['successes']:2d}/{m['trials']} {m['rate']:.2f} [{m['low']:.2f}, "
            f"{m['high']:.2f}]  {test:16s}  {row['d2_to_measured_profile']:.4f}  {row['tci_capacity']:.3f}  "
            f"{cm}  {tn}"
        )
    for pair, t in pairs.items():
        print(f"{pair}: +{t['only_a']}/-{t['only_b']} discordant, exact McNemar p = {t['p_value']:.3f}")
    print("\nsuccess vs failure over all runs' episodes (mean | mean, AUC):")
    for k, v in separations.items():
        if v["auc"] is not None:
            print(f"  {k:20s} {v['success_mean']:.4f} | {v['failure_mean']:.4f}  AUC {v['auc']:.2f}")
    print(json.dumps({"written": str(args.out / "guidance_target.json")}))


if __name__ == "__main__":
    main()
