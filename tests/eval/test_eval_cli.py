"""``regrasp eval``: help, a synthetic run and its report rebuild, one readable line on bad input."""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from eval_helpers import SYNTHETIC

from regrasp.cli import main
from regrasp.eval.cli import register

OPTIONS = ("--category", "--instances", "--yaws", "--trials-per", "--seed", "--workers", "--backend",
           "--ray-address", "--trial-fn", "--out", "--max-retries", "--no-report")


def test_help_explains_every_option(capsys):
    parser = argparse.ArgumentParser(prog="regrasp")
    register(parser.add_subparsers())
    with pytest.raises(SystemExit):
        parser.parse_args(["eval", "--help"])
    text = capsys.readouterr().out
    for option in OPTIONS:
        assert option in text
    assert "report" in text and "results.jsonl" in text


def test_run_then_rebuild_the_report(tmp_path: Path, capsys):
    out = tmp_path / "run"
    args = ["eval", "--category", "mug", "--instances", "2", "--yaws", "-30,30", "--trial-fn", SYNTHETIC,
            "--out", str(out)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "4 trials" in text and "report.html" in text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["config"]["yaws"] == [-30.0, 30.0] and summary["trials"] == 4
    assert main(args) == 0  # resumed: nothing left to run
    assert "resumed: 4" in capsys.readouterr().out
    (out / "report.html").unlink()
    assert main(["eval", "report", str(out)]) == 0
    assert (out / "report.html").is_file()
    assert json.loads((out / "summary.json").read_text()) == summary


@pytest.mark.parametrize("args, words", [
    ([], "--category"),
    (["--category", "mug"], "--out"),
    (["--category", "teapot", "--instances", "2"], "teapot"),
    (["--category", "mug", "--instances", "/no/such/dir"], "no such folder"),
    (["--category", "mug", "--yaws", "0,east"], "--yaws"),
    (["--category", "mug", "--yaws", "0,0"], "distinct"),
    (["--category", "mug", "--trial-fn", "nowhere:fn"], "trial function"),
    (["--category", "mug", "--workers", "0"], "workers"),
])
def test_bad_input_is_one_line(tmp_path: Path, capsys, args, words):
    if "--out" not in words:
        args = [*args, "--out", str(tmp_path / "run")]
    assert main(["eval", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("regrasp: error:") and len(err.splitlines()) == 1 and words in err


def test_unreachable_ray_address_is_one_clear_error(tmp_path: Path, capsys):
    pytest.importorskip("ray", reason="the ray extra is not installed (pip install -e '.[ray]')")
    start = time.perf_counter()
    code = main(["eval", "--category", "mug", "--instances", "1", "--backend", "ray", "--ray-address",
                 "127.0.0.1:1", "--trial-fn", SYNTHETIC, "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert "--ray-address '127.0.0.1:1'" in err and "reachable" in err
    assert time.perf_counter() - start < 20.0  # not Ray's own minutes of retries


def test_ctrl_c_then_rerun_completes_every_trial_once(tmp_path: Path):
    out = tmp_path / "run"
    # The eval command alone (`regrasp` itself also imports every other group: seconds per start).
    driver = ("import argparse, sys; from regrasp.eval.cli import register; p = argparse.ArgumentParser(); "
              "register(p.add_subparsers()); a = p.parse_args(sys.argv[1:]); sys.exit(a.func(a))")
    cmd = [sys.executable, "-c", driver, "eval", "--category", "mug", "--instances", "4", "--workers", "2",
           "--trial-fn", "regrasp.eval.synthetic:sleepy_trial", "--no-report", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    results = out / "results.jsonl"
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline and (not results.exists() or len(results.read_text().splitlines()) < 2):
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "rerun the same command" in stdout and "Traceback" not in stderr
    finished = len(results.read_text().splitlines())
    assert 2 <= finished < 12
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert f"resumed: {finished}" in done.stdout
    keys = [json.loads(line)["key"] for line in results.read_text().splitlines()]
    assert len(keys) == len(set(keys)) == 12
