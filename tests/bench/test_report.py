import csv
import json
import re

import pytest
import torch

from manidp.bench.report import write_report
from manidp.bench.report_figures import first_video
from manidp.bench.report_tables import msr_cell
from manidp.bench.results import results_csv
from manidp.data.synthetic_bme import SyntheticBMEConfig, synthesize_bme_demos
from manidp.errors import InvalidInputError
from manidp.eval.stats import wilson_interval
from manidp.spd.mandel import mandel


@pytest.fixture(autouse=True)
def one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _curves():
    demos = synthesize_bme_demos(SyntheticBMEConfig(scenario="turning", n_demos=3, n_steps=30, seed=2))
    t = demos.t[0] - demos.t[0, 0]
    flat = demos.X[0].copy()
    flat[10] = -flat[10]  # one flat-GMR output outside the SPD cone
    return {
        "t": t.tolist(),
        "demos": [{"episode": f"e{j}", "t": t.tolist(), "bme": demos.X[j].tolist()} for j in range(3)],
        "profiles": {"SPD-GMR": demos.X[1].tolist(), "GMM-GMR": flat.tolist()},
        "centres": {"t": [0.5, 1.5, 2.5], "bme": demos.X[0, [5, 15, 25]].tolist()},
    }


def _score(mra):
    return {"mra_mean": mra, "mra_std": 0.01, "mra_per_demo": [mra] * 3, "non_spd_steps": 1, "n_steps": 90,
            "non_spd_share": 1 / 90, "mra_on_spd_steps": mra, "fit_regress_seconds": 0.1}  # fmt: skip


def _method(k, n, tci, eval_dir=None):
    ci = wilson_interval(k, n)
    return {"successes": k, "trials": n, "msr": k / n, "ci95": [ci.low, ci.high], "tci_mean": tci,
            "tci_std": 0.05, "train_seconds": 10.0, "eval_seconds": 5.0, "policy_dir": "p",
            "eval_dir": eval_dir, "seeds": [0], "success_per_seed": [k / n], "margin_mean": 1.2,
            "margin_std": 0.3}  # fmt: skip


def _write_records(folder, n, with_bme):
    folder.mkdir(parents=True)
    demos = synthesize_bme_demos(SyntheticBMEConfig(n_demos=2, n_steps=n, seed=4)).X
    with open(folder / "episodes.jsonl", "w") as f:
        for i in range(n):
            rec = {"seed": 30000 + i, "success": i % 3 != 0, "tci": 0.9}
            if with_bme:
                final, desired = mandel(torch.from_numpy(demos[0, i])), mandel(torch.from_numpy(demos[1, i]))
                rec |= {"bme_final": final.tolist(), "bme_desired": desired.tolist()}
            f.write(json.dumps(rec) + "\n")


@pytest.fixture
def results(tmp_path):
    _write_records(tmp_path / "evals" / "dp", 12, True)
    _write_records(tmp_path / "evals" / "manidp", 12, True)
    (tmp_path / "evals" / "manidp" / "videos").mkdir()
    (tmp_path / "evals" / "manidp" / "videos" / "episode_30000.mp4").write_bytes(b"\0")
    _write_records(tmp_path / "evals" / "dp_plain", 4, False)
    _write_records(tmp_path / "evals" / "manidp_plain", 4, False)
    t1 = {"kind": "bam", "n_demos": 3, "episodes": ["e0", "e1", "e2"], "episode_steps": [30] * 3,
          "n_components": 5, "methods": {"SPD-GMR": {"in_sample": _score(0.95), "leave_one_out": _score(0.9)},
                                         "GMM-GMR": {"in_sample": _score(0.7), "leave_one_out": _score(0.6)}},
          "curves": _curves()}  # fmt: skip
    ev = str(tmp_path / "evals")
    return {
        "config": {"preset": "demo", "trials": 50},
        "tasks": {
            "towel_hanging": {
                "kind": "bam",
                "table1": t1,
                "tuning": {
                    "scales": [0, 0.5, 1],
                    "val_successes": [20, 30, 25],
                    "val_trials": 40,
                    "chosen": 0.5,
                    "val_tci": [0.5, 0.7, 0.72],
                },
                "methods": {
                    "dp": _method(37, 50, 0.61, f"{ev}/dp"),
                    "manidp": _method(44, 50, 0.8, f"{ev}/manidp"),
                    "gmr": _method(13, 50, 0.4),
                },
                "paired": {"dp_vs_manidp": {"n10": 1, "n01": 8, "p_value": 0.0390625}},
            },
            "box_lifting": {
                "kind": "bam",
                "table1": None,
                "tuning": None,
                "methods": {
                    "dp": _method(30, 50, 0.5, f"{ev}/dp_plain"),
                    "manidp": _method(32, 50, 0.52, f"{ev}/manidp_plain"),
                },
                "paired": {"dp_vs_manidp": {"n10": 3, "n01": 5, "p_value": 0.7265625}},
            },
            "plug_removal": {"kind": "brm", "table1": None, "tuning": None, "methods": {}, "paired": None},
        },
        "overall": {"dp": _method(67, 100, 0.55), "manidp": _method(76, 100, 0.66)},
    }


def test_write_report_writes_a_self_contained_report(tmp_path, results):
    out = tmp_path / "report"
    written = write_report(results, out)
    figures = ("fig5", "fig4_cone", "fig4_slices", "fig4_section", "fig6", "sweep")
    for key in ("report_md", "report_html", "results_csv", *(f"{f}_towel_hanging" for f in figures)):
        assert written[key].is_file() and written[key].parent == out, key
    pngs = sorted(out.glob("*.png"))
    assert len(pngs) == 6 and all(p.stat().st_size < 200_000 for p in pngs)
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    html = (out / "report.html").read_text()
    sources = re.findall(r'<img[^>]*src="([^"]*)"', html)
    assert len(sources) == 6 and all(s.startswith("data:image/png;base64,") for s in sources)
    assert not re.search(r"(src|href)=\"[^\"]*\.png\"", html) and "http" not in html
    assert 'href="../evals/manidp/videos/episode_30000.mp4"' in html
    md = (out / "report.md").read_text()
    for pic in ("fig5_towel_hanging.png", "fig6_towel_hanging.png", "sweep_towel_hanging.png"):
        assert f"]({pic})" in md
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert [(r["task"], r["method"]) for r in rows] == [
        ("box_lifting", "dp"), ("box_lifting", "manidp"), ("towel_hanging", "dp"), ("towel_hanging", "gmr"),
        ("towel_hanging", "manidp"), ("overall", "dp"), ("overall", "manidp"),
    ]  # fmt: skip
    assert (out / "results.csv").read_text() == results_csv(results)  # one writer: the bench's
    assert rows[0]["policy_dir"] == "p" and rows[0]["tci_std"] == "0.05"


def test_report_tables_intervals_and_not_run(tmp_path, results):
    write_report(results, tmp_path)
    md = (tmp_path / "report.md").read_text()
    lines = md.splitlines()
    towel = next(r for r in lines if r.startswith("| Towel hanging |"))
    ci = wilson_interval(44, 50)
    cell = f"44/50 ({100 * ci.rate:.0f}%) [{100 * ci.low:.0f}-{100 * ci.high:.0f}%]"
    assert cell in towel and msr_cell({"successes": 44, "trials": 50}) == cell
    assert towel.split(" | ")[1] == "not run"  # ACT was not run on towel hanging
    plug = next(r for r in lines if r.startswith("| Plug removal |"))
    assert plug.count("not run") == 8
    overall = next(r for r in lines if r.startswith("| Overall |"))
    assert "67/100" in overall and "76/100" in overall and "0.660 ± 0.050" in overall
    # Table I: the paper's columns are there; plate wiping was not run
    mra_row = next(r for r in lines if r.startswith("| MRA, in sample |"))
    assert "0.9500 ± 0.0100" in mra_row and "0.7000 ± 0.0100" in mra_row and "not run" in mra_row
    assert "| paper (real robot) | 0.58 ± 0.02 | 0.65 ± 0.03 | 0.91 ± 0.01 | 0.93 ± 0.04 |" in md
    assert (
        "| metric | GMM-GMR: Plate wiping | GMM-GMR: Towel hanging | ManiDP (SPD-GMR): Plate wiping |" in md
    )
    # the paired tests, saying where the difference is not significant
    assert re.search(
        r"Towel hanging: 1 episodes where only DP.*8 where only ManiDP.*p = 0.0391, significant", md
    )
    assert re.search(r"Box lifting: .*p = 0.727, NOT significant", md)
    assert "Plug removal: not run" in md
    assert "guidance scale tuning not run" in md and "chosen λ = 0.5" in md and "λ=0.5: 30/40" in md
    assert "validation MSR against λ and mean TCI" in md
    assert "margin" in md and "1.200 ± 0.300" in md
    # Fig. 6 of box lifting: the records lack the BME fields, and the report names them
    assert re.search(r"Fig. 6 .*not drawn: the episode records of ManiDP in .* have no bme_final field", md)
    assert "Fig. 4 / Fig. 5: not run" in md
    assert "85.00%" in md and "53.33%" in md  # the paper's overall row


def test_existing_results_csv_is_kept_and_bad_results_are_refused(tmp_path, results):
    (tmp_path / "results.csv").write_text("bench's own\n")
    assert "results_csv" not in write_report(results, tmp_path)
    assert (tmp_path / "results.csv").read_text() == "bench's own\n"
    with pytest.raises(InvalidInputError, match="tasks"):
        write_report({"methods": {}}, tmp_path)
    results["tasks"]["box_lifting"]["methods"]["xyz"] = {}
    with pytest.raises(InvalidInputError, match="unknown methods"):
        write_report(results, tmp_path)
    del results["tasks"]["box_lifting"]["methods"]["xyz"]
    results["tasks"]["box_lifting"]["methods"]["dp"]["successes"] = 60
    with pytest.raises(InvalidInputError, match="successes <= trials"):
        write_report(results, tmp_path)


def test_first_video_finds_the_chunks_videos_by_seed(tmp_path):
    """The bench's evaluations record their videos inside the chunk folders seeds_<a>-<b>/videos/."""
    for chunk, seeds in (("seeds_30010-30019", (30010,)), ("seeds_30000-30009", (30009, 30002))):
        (tmp_path / chunk / "videos").mkdir(parents=True)
        for s in seeds:
            (tmp_path / chunk / "videos" / f"episode_{s}.mp4").write_bytes(b"\0")
    (tmp_path / "seeds_30000-30009" / "videos" / "notes.txt").write_text("not a video")
    assert first_video(tmp_path) == tmp_path / "seeds_30000-30009" / "videos" / "episode_30002.mp4"
    assert first_video(tmp_path / "missing") is None
    assert first_video(None) is None
