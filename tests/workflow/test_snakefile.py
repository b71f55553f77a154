"""workflow/Snakefile run for real on two tiny synthetic sequences, and the SLURM profile."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from nidtools.config import config_from_yaml
from nidtools.evaluate.summary import read_csv
from nidtools.slam.run.checkpoint import load_checkpoint
from tests.helpers.workflow import nid_command

pytest.importorskip("snakemake")

REPO = Path(__file__).resolve().parents[2]
SNAKEFILE = REPO / "workflow" / "Snakefile"
TINY = {"frames": 8, "width": 128, "height": 96}


def write_config(tmp_path: Path, sequences: list[dict], variants: list[dict], **extra) -> Path:
    doc = {
        "results": "results",
        "nid": nid_command(),
        "sequences": sequences,
        "variants": variants,
        "threads": {"preprocess": 1, "slam": 2, "mesh": 1},
        **extra,
    }
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def snakemake(workdir: Path, config: Path, *args: str, check: bool = True):
    cmd = [
        sys.executable, "-m", "snakemake", "-s", str(SNAKEFILE), "--directory", str(workdir),
        "--configfile", str(config), *args,
    ]  # fmt: skip
    res = subprocess.run(cmd, capture_output=True, text=True)
    if check and res.returncode != 0:
        pytest.fail(
            f"snakemake {' '.join(args)} failed:\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}"
        )
    return res


ONE_THREAD = {"preprocess": 1, "slam": 1, "mesh": 1}
COARSE = ["mesh.voxel_m=0.05", "evaluate.samples=20000"]  # quick mesh and mesh metrics
SEQUENCES = [
    {
        "name": "hand",
        "synth": {**TINY, "motion": "handheld", "actors": 1, "seed": 0},
        "set": COARSE,
    },
    {
        "name": "turn",
        "synth": {**TINY, "motion": "rotation", "actors": 0, "seed": 1},
        "set": COARSE,
    },
]
VARIANTS = [
    {"name": "default", "set": []},
    {"name": "nograph", "set": ["slam.graph.enabled=false"]},
]


@pytest.fixture(scope="module")
def workflow_run(tmp_path_factory):
    """One real run of the workflow: 2 sequences x 2 variants, on 2 cores."""
    tmp = tmp_path_factory.mktemp("workflow")
    # One thread per job, two jobs side by side (a slam job on one thread maps in its
    # own process's time, so it starts no mapping process).
    config = write_config(tmp, SEQUENCES, VARIANTS, threads=ONE_THREAD)
    snakemake(tmp, config, "--cores", "2")
    return tmp, config


@pytest.mark.slow
def test_the_table_has_a_row_per_sequence_and_variant_equal_to_nid_evaluate(workflow_run):
    tmp, _ = workflow_run
    results = tmp / "results"
    rows = read_csv(results / "summary.csv")
    assert [(r["sequence"], r["variant"]) for r in rows] == [
        ("hand", "default"), ("hand", "nograph"), ("turn", "default"), ("turn", "nograph"),
    ]  # fmt: skip
    for name in ("summary.md", "summary.png"):
        assert (results / name).stat().st_size > 0
    md = (results / "summary.md").read_text().splitlines()
    assert len([ln for ln in md if ln.startswith("|")]) == 2 + len(rows)
    # An unreliable rotation ATE (these short paths are nearly straight) is marked.
    unreliable = [r for r in rows if r["ate_rot_unreliable"] == "True"]
    assert ("rotation ATE unreliable" in md[-1]) == bool(unreliable)

    # nid evaluate by hand on one run gives the numbers of its row.
    run = results / "hand" / "nograph"
    seq = results / "sequences" / "hand"
    by_hand = tmp / "by_hand.json"
    subprocess.run(
        [nid_command(), "evaluate", run / "traj.txt", "--gt", seq / "groundtruth.txt",
         "--mesh", run / "mesh.ply", "--gt-mesh", seq / "mesh_seen.ply", "-o", by_hand, "-q",
         *[a for kv in COARSE for a in ("--set", kv)]],
        check=True,
    )  # fmt: skip
    doc = json.loads(by_hand.read_text())
    row = next(r for r in rows if (r["sequence"], r["variant"]) == ("hand", "nograph"))
    traj, rec = doc["trajectories"][0], doc["reconstruction"]
    assert float(row["ate_cm"]) == pytest.approx(100 * traj["ate"]["trans_m"]["rmse"], rel=1e-9)
    assert float(row["rpe_trans_cm"]) == pytest.approx(100 * traj["rpe"]["trans_m"]["rmse"])
    assert float(row["rpe_rot_deg"]) == pytest.approx(traj["rpe"]["rot_deg"]["rmse"])
    assert float(row["accuracy_cm"]) == pytest.approx(rec["accuracy_cm"], rel=1e-9)
    assert float(row["completion_cm"]) == pytest.approx(rec["completion_cm"], rel=1e-9)
    assert float(row["completion_ratio_pct"]) == pytest.approx(rec["completion_ratio_pct"])
    assert int(row["frames"]) == TINY["frames"]
    assert 0 < float(row["s_per_frame"]) < 60
    # The variant reached slam: its stored config has the override, the default's not.
    for variant, enabled in (("default", True), ("nograph", False)):
        ckpt = load_checkpoint(results / "hand" / variant / "ckpt.pt")
        assert config_from_yaml(ckpt["config_yaml"]).slam.graph.enabled is enabled
    # Logs per job, and threads reached nid.
    assert (tmp / "logs" / "slam" / "hand-default.log").exists()


@pytest.mark.slow
def test_a_rerun_does_nothing_and_a_changed_variant_reruns_only_its_jobs(workflow_run, tmp_path):
    tmp, config = workflow_run
    res = snakemake(tmp, config, "-n", "--cores", "2")
    assert "Nothing to be done" in res.stdout + res.stderr
    changed = write_config(
        tmp_path,
        SEQUENCES,
        [VARIANTS[0], {"name": "nograph", "set": ["slam.graph.edges=2"]}],
        threads=ONE_THREAD,
    )
    res = snakemake(tmp, changed, "-n", "--cores", "2")
    jobs = dict(re.findall(r"^(\w+)\s+(\d+)$", res.stdout, flags=re.M))
    # The two sequences' nograph runs and the table; nothing of the default variant.
    assert {k: jobs.get(k) for k in ("slam", "extract_mesh", "evaluate", "summary")} == {
        "slam": "2", "extract_mesh": "2", "evaluate": "2", "summary": "1",
    }, res.stdout  # fmt: skip
    assert "synth" not in jobs and "preprocess" not in jobs


@pytest.mark.slow
def test_a_failed_job_leaves_nothing_taken_as_done(tmp_path):
    # A `nid` whose slam writes its outputs and then fails, as a crash after writing would.
    fake = tmp_path / "nid-failing-slam"
    fake.write_text(
        "#!/bin/sh\n"
        f'"{nid_command()}" "$@" || exit $?\n'
        '[ "$1" = slam ] && { echo "error: injected failure" >&2; exit 1; }\n'
        "exit 0\n"
    )
    fake.chmod(0o755)
    seqs = [{"name": "hand", "synth": {**TINY, "frames": 4, "actors": 0}}]
    config = write_config(tmp_path, seqs, [VARIANTS[0]], nid=str(fake), threads=ONE_THREAD)
    res = snakemake(tmp_path, config, "--cores", "2", check=False)
    assert res.returncode != 0
    run = tmp_path / "results" / "hand" / "default"
    for name in ("traj.txt", "ckpt.pt", "log.jsonl", "metrics.json"):
        assert not (run / name).exists(), name
    assert (tmp_path / "results" / "hand" / "frames.h5").exists()  # the good job's output stays
    assert "injected failure" in (tmp_path / "logs" / "slam" / "hand-default.log").read_text()
    again = snakemake(tmp_path, config, "-n", "--cores", "2")
    assert re.search(r"^slam\s+1$", again.stdout, flags=re.M), again.stdout


def test_the_slurm_profile_parses_and_gives_every_rule_resources(tmp_path):
    pytest.importorskip("snakemake_executor_plugin_slurm")
    real = [{"name": "real", "path": str(tmp_path / "data" / "seq"), "model": "m.onnx"}]
    (tmp_path / "data" / "seq").mkdir(parents=True)
    (tmp_path / "m.onnx").write_bytes(b"")  # an input of preprocess; a dry run reads nothing
    seqs = [*SEQUENCES[:1], *real]
    variants = [*VARIANTS, {"name": "tight", "set": ["preprocess.refine.radius_px=3"]}]
    config = write_config(tmp_path, seqs, variants)
    res = snakemake(tmp_path, config, "-n", "--profile", str(REPO / "profiles" / "slurm"))
    blocks = re.split(r"\n(?=rule \w+:)", res.stdout)
    jobs = [b for b in blocks if b.startswith("rule ") and not b.startswith("rule all:")]
    rules = {b.split(":")[0].split()[1] for b in jobs}
    assert rules == {
        "synth", "preprocess", "preprocess_variant", "slam", "extract_mesh", "evaluate", "summary",
    }  # fmt: skip
    for block in jobs:
        resources = re.search(r"resources: (.*)", block).group(1)
        for key in ("mem_mb=", "runtime=", "slurm_partition="):
            assert key in resources, block
    slam_jobs = [b for b in jobs if b.startswith("rule slam:")]
    assert all("--threads 2" in b for b in slam_jobs)


def test_the_default_config_is_two_synthetic_sequences():
    doc = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    assert len(doc["sequences"]) == 2
    assert all("synth" in s for s in doc["sequences"])


def test_a_config_without_sequences_is_refused(tmp_path):
    config = write_config(tmp_path, [], VARIANTS)
    res = snakemake(tmp_path, config, "-n", check=False)
    assert res.returncode != 0
    assert "lists no sequences" in res.stdout + res.stderr
