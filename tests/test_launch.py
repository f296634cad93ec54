"""The launcher (show3d_kit/launch/): train-all's rows x seeds as submitit jobs.

Run on this CPU with submitit's local executor (``--launcher local``: each job a process
of this machine, as on a multi-GPU node without GPUs). Two rows and two seeds at smoke
scale (the real registry, one short epoch) give the in-process table; a job killed
part-way names its log in one line and resumes from its checkpoint on the next call.
"""

from __future__ import annotations

import csv
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_dataset import make_split  # noqa: E402

pytest.importorskip("submitit")

REPO = Path(__file__).resolve().parents[1]
VARIANTS = ("dino_direct", "twoview_endpoints")
#: smoke scale, shrunk as test_train.py shrinks it: one epoch of global batch 4
SETS = ("epochs=1", "global_batch=4", "micro_batch=4", "workers=0", "progress=false")
#: the metric columns of ablation.csv (train/predict seconds differ from run to run)
SCORES = ("method", "key", "left_ade_mm", "right_ade_mm", "mean_ade_mm", "acc10_percent")


def _data(tmp: Path) -> tuple[Path, Path, Path]:
    from show3d_kit.data.schema import read_manifest, write_manifest

    manifest, store, _ = make_split(tmp)
    eval_manifest = tmp / "eval.parquet"
    write_manifest(read_manifest(manifest).iloc[::2], eval_manifest, "eval", view_rule="headset0")
    return manifest, eval_manifest, store


def _args(
    data: tuple[Path, Path, Path], out: Path, *extra: str, sets=SETS, variants=VARIANTS
) -> list[str]:
    manifest, eval_manifest, store = data
    args = ["train-all", "--train", str(manifest), "--eval", str(eval_manifest)]
    args += ["--store", str(store), "--out", str(out)]
    args += [a for v in variants for a in ("--variant", v)]
    return args + [a for kv in sets for a in ("--set", kv)] + list(extra)


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env["OMP_NUM_THREADS"] = "1"
    return env


def _kit(*args: str, **kw) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "show3d_kit.cli.main", *args]
    return subprocess.Popen(
        cmd, env=_env(), cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **kw
    )


def _job_dirs(out: Path) -> list[Path]:
    """The jobs' folders of a launch (``launch/<job id>/``)."""
    return [p for p in (out / "launch").iterdir() if p.is_dir() and p.name.isdigit()]


def _scores(csv_path: Path) -> list[dict[str, str]]:
    rows = csv.DictReader(io.StringIO(csv_path.read_text()))
    return [{k: r[k] for k in SCORES + ("step_delta_mean_ade_mm",)} for r in rows]


@pytest.mark.slow
def test_local_jobs_give_the_in_process_table(tmp_path: Path) -> None:
    data = _data(tmp_path)
    seeds = ("--seed", "0", "--seed", "1")
    here = _kit(*_args(data, tmp_path / "here", *seeds))
    assert here.wait() == 0, here.stdout.read()
    jobs = _kit(
        *_args(data, tmp_path / "jobs", *seeds, "--launcher", "local", "--gpus-per-job", "0")
    )
    output = jobs.communicate()[0]
    assert jobs.returncode == 0, output
    submitted = [line for line in output.splitlines() if ": submitted as job " in line]
    assert len(submitted) == 4 and len(set(line.split()[-3] for line in submitted)) == 4
    assert len(_job_dirs(tmp_path / "jobs")) == 4
    for seed in (0, 1):
        a, b = tmp_path / "here" / f"seed{seed}", tmp_path / "jobs" / f"seed{seed}"
        assert _scores(a / "ablation.csv") == _scores(b / "ablation.csv")
        for v in VARIANTS:
            run = json.loads((b / "runs" / v / "run.json").read_text())
            assert run["status"] == "complete" and run["train_config"]["seed"] == seed
    # the seeds differ (else the test could not tell them apart), and the summary is the same
    assert _scores(tmp_path / "here/seed0/ablation.csv") != _scores(
        tmp_path / "here/seed1/ablation.csv"
    )
    summary = [json.loads((tmp_path / d / "ablation.json").read_text()) for d in ("here", "jobs")]
    assert summary[0]["rows"] == summary[1]["rows"] and summary[0]["seeds"] == [0, 1]
    # the multi-seed folder is the kit's: a second call reuses every run and remakes the tables
    again = _kit(*_args(data, tmp_path / "here", *seeds))
    assert again.wait() == 0, again.stdout.read()
    assert json.loads((tmp_path / "here" / "ablation.json").read_text()) == summary[0]


def _children(pid: int) -> list[int]:
    kids = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    return [int(k) for k in kids] + [g for k in kids for g in _children(int(k))]


@pytest.mark.slow
def test_a_killed_job_names_its_log_and_resumes(tmp_path: Path) -> None:
    data = _data(tmp_path)
    out = tmp_path / "jobs"
    slow = (*SETS, "epochs=3", "checkpoint_every_steps=1")
    local = ("--launcher", "local", "--gpus-per-job", "0")
    args = _args(data, out, *local, sets=slow, variants=VARIANTS[:1])
    launcher = _kit(*args)
    run_dir = out / "runs" / VARIANTS[0]
    deadline = time.time() + 300
    while not (run_dir / "checkpoint.pt").exists():
        assert launcher.poll() is None, launcher.stdout.read()
        assert time.time() < deadline
        time.sleep(0.05)
    (job_dir,) = _job_dirs(out)
    controller = int(job_dir.name)  # a local job's id is its controller's pid
    for pid in [*_children(controller), controller]:
        os.kill(pid, signal.SIGKILL)
    output = launcher.communicate()[0]
    assert launcher.returncode == 2, output
    failed = [line for line in output.splitlines() if "failed" in line]
    assert len(failed) == 1 and f"train-all {VARIANTS[0]} failed: " in failed[0]
    assert str(job_dir) in failed[0] and "Traceback" not in output
    run = json.loads((run_dir / "run.json").read_text())
    log_before = (run_dir / "log.jsonl").read_text().splitlines()
    from show3d_kit.training.checkpoint import load_checkpoint

    step = load_checkpoint(run_dir / "checkpoint.pt")["step"]
    assert run["status"] == "running" and 0 < step < run["total_steps"]
    again = _kit(*args)
    output = again.communicate()[0]
    assert again.returncode == 0, output
    run = json.loads((run_dir / "run.json").read_text())
    assert run["status"] == "complete"
    log_after = (run_dir / "log.jsonl").read_text().splitlines()
    assert [json.loads(x)["step"] for x in log_after] == list(range(1, run["total_steps"] + 1))
    # resumed, not redone: the steps up to the checkpoint keep their lines (wall times included)
    assert log_after[:step] == log_before[:step]
    assert output.count(": submitted as job ") == 1 and (out / "ablation.md").is_file()
    table = _scores(out / "ablation.csv")
    # once every run is complete and predicted, nothing is submitted: the table is remade here
    third = _kit(*args)
    output = third.communicate()[0]
    assert third.returncode == 0 and "submitted" not in output, output
    assert _scores(out / "ablation.csv") == table
    # a request with other settings is refused as in process: one line, nothing submitted
    other = _args(data, out, *local, sets=(*slow, "lr_head=1e-5"), variants=VARIANTS[:1])
    refused = _kit(*other)
    output = refused.communicate()[0]
    assert refused.returncode == 2 and output.count("\n") == 1, output
    assert "train_config.lr_head" in output and "pass --force" in output


def test_jobs_return_their_results_and_a_failure_is_one_line_naming_its_log(tmp_path: Path) -> None:
    """Two local jobs (os.path.getsize: no torch in the job): one result, one error whose line
    names the error and the job's log, which holds the traceback."""
    from show3d_kit.errors import KitError
    from show3d_kit.launch.executor import run_jobs
    from show3d_kit.launch.jobs import Job
    from show3d_kit.launch.options import LaunchOptions

    there = tmp_path / "there.txt"
    there.write_text("12345")
    options = LaunchOptions("local", tmp_path / "launch", gpus_per_job=0, time_limit_min=2)
    assert run_jobs([Job("size", os.path.getsize, (str(there),))], options) == [5]
    jobs = [
        Job("size", os.path.getsize, (str(there),)),
        Job("missing", os.path.getsize, (str(tmp_path / "nope.txt"),)),
    ]
    with pytest.raises(KitError) as err:
        run_jobs(jobs, options)
    line = str(err.value)
    assert "\n" not in line and line.startswith("1 of 2 jobs failed: missing failed: ")
    assert "FileNotFoundError" in line and "nope.txt" in line
    log = Path(line.rsplit("(log: ", 1)[1].rstrip(")"))
    assert log.is_file() and "Traceback" in log.read_text()
    with pytest.raises(KitError, match="unknown launcher 'pbs'"):
        LaunchOptions("pbs", tmp_path)


@pytest.mark.slow
def test_science_seeds_as_local_jobs_give_the_in_process_table(tmp_path: Path) -> None:
    """One row of the science table with two seeds (the real smoke model, one short epoch)."""
    manifest, _, store = _data(tmp_path)
    train_cfg = tmp_path / "train.toml"
    train_cfg.write_text(
        'epochs = 1\nglobal_batch = 4\nmicro_batch = 4\nworkers = 0\ndevice = "cpu"\n'
        "bf16 = false\nprogress = false\n"
    )
    model_cfg = REPO / "pipelines" / "variants" / "dino_direct.smoke.toml"
    config = tmp_path / "science.toml"
    config.write_text(
        f'seeds = [0, 1]\nn_boot = 50\n\n[[rows]]\nkey = "direct"\nname = "Direct"\n'
        f'variant = "dino_direct"\nmodel_config = "{model_cfg}"\ntrain_config = "{train_cfg}"\n'
    )
    common = ["science", "--config", str(config), "--train", str(manifest)]
    common += ["--eval", str(manifest), "--store", str(store)]
    here = _kit(*common, "--out", str(tmp_path / "here"))
    assert here.wait() == 0, here.stdout.read()
    jobs = _kit(
        *common, "--out", str(tmp_path / "jobs"), "--launcher", "local", "--gpus-per-job", "0"
    )
    output = jobs.communicate()[0]
    assert jobs.returncode == 0, output
    assert output.count(": submitted as job ") == 2 and len(_job_dirs(tmp_path / "jobs")) == 2
    a, b = (
        json.loads((tmp_path / d / "ablation.json").read_text())["rows"] for d in ("here", "jobs")
    )
    assert [r["per_seed_mean_ade_mm"] for r in a] == [r["per_seed_mean_ade_mm"] for r in b]
    assert len(a[0]["per_seed_mean_ade_mm"]) == 2


@pytest.mark.slow
def test_experts_as_local_jobs_equal_the_in_process_experts(tmp_path: Path) -> None:
    import torch

    from show3d_kit.experiments.finetune import object_targets
    from show3d_kit.training.checkpoint import load_checkpoint
    from show3d_kit.training.loop import train
    from show3d_kit.training.requests import TrainRequest

    manifest, _, store = _data(tmp_path)
    tiny = {"epochs": 1, "global_batch": 2, "micro_batch": 2, "max_steps": 2, "workers": 0}
    tiny["progress"] = False
    smoke = REPO / "pipelines" / "train" / "smoke.toml"
    base = train(
        TrainRequest("dino_direct", smoke, manifest, store, tmp_path / "base", overrides=tiny)
    )
    args = ["finetune", "--base", str(base), "--all-objects", "--min-targets", "1"]
    args += ["--train", str(manifest), "--store", str(store)]
    args += [a for k, v in tiny.items() for a in ("--set", f"{k}={str(v).lower()}")]
    here = _kit(*args, "--out", str(tmp_path / "here"))  # in process, the same thread settings
    assert here.wait() == 0, here.stdout.read()
    aliases = sorted(p.name for p in (tmp_path / "here").iterdir() if p.is_dir())
    assert aliases == sorted(object_targets(manifest)) and len(aliases) >= 2
    jobs = _kit(
        *args, "--out", str(tmp_path / "jobs"), "--launcher", "local", "--gpus-per-job", "0"
    )
    output = jobs.communicate()[0]
    assert jobs.returncode == 0, output
    assert output.count(": submitted as job ") == len(aliases)
    for alias in aliases:
        a = load_checkpoint(tmp_path / "here" / alias / "checkpoint.pt")["model"]
        b = load_checkpoint(tmp_path / "jobs" / alias / "checkpoint.pt")["model"]
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a), alias


def record_rank(folder: str) -> None:
    """A job's target: one file per torchrun process, named by its rank and world size."""
    Path(folder, f"rank{os.environ['RANK']}_of_{os.environ['WORLD_SIZE']}").write_text("")


def test_a_job_of_several_gpus_runs_torchrun_over_them(tmp_path: Path, monkeypatch) -> None:
    """The job itself (no scheduler): gpus = 2 starts two processes under torchrun (on the CPU
    here), each running the target with its rank; a failing rank fails the job."""
    from show3d_kit.launch.jobs import Job

    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(REPO), str(REPO / "tests")]))
    monkeypatch.delenv("LOCAL_RANK", raising=False)
    Job("two", record_rank, (str(tmp_path),), gpus=2)()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rank0_of_2", "rank1_of_2"]
    with pytest.raises(RuntimeError, match="torchrun over 2 GPUs exited with status"):
        Job("bad", record_rank, (str(tmp_path / "missing"),), gpus=2)()


def test_slurm_jobs_ask_for_the_options_and_no_slurm_is_one_line(
    tmp_path: Path, monkeypatch
) -> None:
    """The sbatch script of a job names its partition, account, GPUs, CPUs and time limit (a
    stand-in ``srun`` on PATH lets submitit write it); without SLURM the command is one line."""
    from show3d_kit.launch.executor import executor_for
    from show3d_kit.launch.jobs import Job
    from show3d_kit.launch.options import LaunchOptions

    options = LaunchOptions(
        "slurm", tmp_path / "launch", gpus_per_job=2, time_limit_min=360, cpus_per_job=12,
        partition="gpu", account="myproject",
    )  # fmt: skip
    job = Job("train-all full_jssr seed 1", os.path.getsize, ("x",), gpus=2)
    here = subprocess.run(["which", "srun"], capture_output=True).returncode == 0
    if not here:
        res = _kit(*_args(_data(tmp_path), tmp_path / "r", "--launcher", "slurm"))
        output = res.communicate()[0]
        assert res.returncode == 2 and output.count("\n") == 1, output
        assert "--launcher slurm: " in output and "srun" in output and "Traceback" not in output
        assert not (tmp_path / "r").exists()  # refused before anything is written
    fake = tmp_path / "bin"
    fake.mkdir()
    (fake / "srun").write_text("#!/bin/sh\nexit 0\n")
    (fake / "srun").chmod(0o755)
    monkeypatch.setenv("PATH", f"{fake}{os.pathsep}{os.environ['PATH']}")
    script = executor_for(options, job)._executor._make_submission_file_text("python -m x", "u")
    for line in (
        "#SBATCH --partition=gpu",
        "#SBATCH --account=myproject",
        "#SBATCH --gpus-per-node=2",
        "#SBATCH --cpus-per-task=12",
        "#SBATCH --time=360",
        "#SBATCH --job-name=show3d-train-all_full_jssr_seed_1",
        "#SBATCH --ntasks-per-node=1",
    ):
        assert line in script.splitlines(), (line, script)
