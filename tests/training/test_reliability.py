"""Reliability: kill -9 at scripted points of the checkpoint protocol, NaN injection, SIGINT/SIGTERM,
crafted payloads, damaged files and checked resumes, all on tiny runs."""

from __future__ import annotations

import importlib.util
import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import time
import traceback
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from torchrl_gruode.objectives.sac import RecurrentSACLoss
from torchrl_gruode.training import builders, checkpoint, loop
from torchrl_gruode.training.checkpoint import CheckpointError, latest_checkpoint, list_checkpoints
from torchrl_gruode.training.guard import NonFiniteError

ROOT = Path(__file__).resolve().parents[2]

#: 100 random frames, then 3 updates per 100-frame batch; a checkpoint every 100 frames.
TINY = [
    "frames.total=300", "frames.init_random=100", "frames.per_batch=100", "updates_per_frame=0.03",
    "buffer.num_slices=4", "buffer.slice_len=8", "buffer.size=10000", "eval.every_frames=1000",
    "eval.episodes=1", "checkpoint.every_frames=100", "progress=false", "log_every_updates=1",
    "encoder.hidden_size=16", "encoder.context_size=4", "optim.num_cells=[32,32]", "algo=sac",
    "frames.init_updates=false", "optim.sequential=false",  # the counts below: one joint step per update
]  # fmt: skip


def _load_train():
    spec = importlib.util.spec_from_file_location("recipe_train_rel", ROOT / "recipes" / "train.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


RECIPE = _load_train()


def config(*overrides, name="train"):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose(name, overrides=[*TINY, *overrides] if name == "train" else list(overrides))


def train(run_dir, *overrides):
    return RECIPE.train(config(*overrides), run_dir)


def forked(fn, log: Path, timeout: float = 120.0) -> tuple[int, int]:
    """Run ``fn()`` in a forked child (no import cost); ``(pid, exit code)``, -signal when killed."""
    pid = os.fork()
    if pid == 0:  # the child
        code = 1
        try:
            out = open(log, "w", buffering=1)
            os.dup2(out.fileno(), 1)
            os.dup2(out.fileno(), 2)
            sys.stdout = sys.stderr = out
            torch.set_num_threads(1)
            fn()
            code = 0
        except SystemExit as err:
            code = err.code if isinstance(err.code, int) else 1
        except BaseException:  # noqa: BLE001
            traceback.print_exc()
        finally:
            sys.stdout.flush()
            os._exit(code)
    return pid, _wait(pid, timeout)


def _wait(pid: int, timeout: float) -> int:
    deadline = time.monotonic() + timeout
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return os.waitstatus_to_exitcode(status)
        if time.monotonic() > deadline:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            raise TimeoutError(f"child {pid} ran over {timeout} s")
        time.sleep(0.02)


def csv_rows(run_dir: Path) -> dict[str, list[str]]:
    return {
        p.relative_to(run_dir).as_posix(): p.read_text().splitlines()
        for p in sorted((run_dir / "logs").rglob("*.csv"))
    }


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted tiny run: its summary and CSV rows."""
    run_dir = tmp_path_factory.mktemp("reference")
    summary = train(run_dir)
    return {"summary": summary, "rows": csv_rows(run_dir), "dir": run_dir}


def assert_same_losses(a: dict, b: dict) -> None:
    assert a["updates"] == b["updates"] and len(a["history"]["losses"]) == len(b["history"]["losses"])
    for x, y in zip(a["history"]["losses"], b["history"]["losses"]):
        for key in ("loss_qvalue", "loss_actor", "alpha"):
            assert x[key] == pytest.approx(y[key], rel=1e-4, abs=1e-6), key


# --- kill -9 at scripted points of the write protocol, then resume


def _kill_at(point: str, nth: int):
    """Patch the checkpoint protocol of this (forked) process to SIGKILL itself at ``point``."""
    die = lambda: os.kill(os.getpid(), signal.SIGKILL)  # noqa: E731
    saves = {"n": 0}
    save_checkpoint = loop.save_checkpoint  # the recipe's checkpoint step calls it

    def counting(*args, **kwargs):
        saves["n"] += 1
        return save_checkpoint(*args, **kwargs)

    loop.save_checkpoint = counting
    armed = lambda: saves["n"] == nth  # noqa: E731
    if point in ("state", "buffer"):
        save_file, target = checkpoint._save_file, "state.pt" if point == "state" else "buffer.pt"

        def half_written(obj, path):
            save_file(obj, path)
            if armed() and Path(path).name == target:
                Path(path).write_bytes(Path(path).read_bytes()[:100])
                die()

        checkpoint._save_file = half_written
    elif point == "pointer":
        replace = os.replace

        def before_pointer(src, dst):
            if armed() and Path(dst).name == checkpoint.LATEST:
                die()
            return replace(src, dst)

        os.replace = before_pointer
    elif point == "rotate":
        rmtree = shutil.rmtree

        def half_removed(path, *args, **kwargs):
            if armed() and not Path(path).name.startswith("."):
                files = sorted(p for p in Path(path).rglob("*") if p.is_file())
                files[0].unlink()
                die()
            return rmtree(path, *args, **kwargs)

        shutil.rmtree = half_removed


@pytest.mark.parametrize("point,resumed_at", [("state", 100), ("buffer", 100), ("pointer", 100),
                                              ("rotate", 200)])  # fmt: skip
def test_kill_during_a_checkpoint_then_resume_replays_the_uninterrupted_run(
    tmp_path, reference, point, resumed_at
):
    run_dir = tmp_path / "run"

    def killed_run():
        _kill_at(point, nth=2)  # the checkpoint at 200 frames
        train(run_dir)

    _, code = forked(killed_run, tmp_path / "child.log")
    assert code == -signal.SIGKILL, (tmp_path / "child.log").read_text()[-2000:]
    state, path = checkpoint.load_checkpoint(run_dir / "checkpoints")
    assert state["frames"] == resumed_at  # the pointer always names a complete checkpoint
    resumed = train(run_dir, "resume=true")
    assert resumed["frames"] == 300
    assert_same_losses(resumed, reference["summary"])
    assert csv_rows(run_dir).keys() == reference["rows"].keys()
    for name, rows in csv_rows(run_dir).items():  # no duplicated or missing row
        steps = [r.split(",")[0] for r in rows]
        assert steps == [r.split(",")[0] for r in reference["rows"][name]], name
    assert [p.name for p in list_checkpoints(run_dir / "checkpoints")] == [latest_checkpoint(
        run_dir / "checkpoints").name]  # keep=1 after the next save; leftovers cleaned  # fmt: skip
    assert not [p for p in (run_dir / "checkpoints").iterdir() if p.name.endswith(".tmp") and p.is_dir()]


# --- non-finite values


def _nan_losses(monkeypatch, calls: set[int]):
    """Make ``loss_qvalue`` NaN at the given (1-based) loss computations."""
    losses = RecurrentSACLoss.losses
    count = {"n": 0}

    def poisoned(self, batch, **kwargs):
        out = losses(self, batch, **kwargs)
        count["n"] += 1
        if count["n"] in calls:
            out["loss_qvalue"] = out["loss_qvalue"] * float("nan")
        return out

    monkeypatch.setattr(RecurrentSACLoss, "losses", poisoned)


def test_a_nan_loss_stops_the_run_and_keeps_the_last_finite_checkpoint(tmp_path, monkeypatch):
    _nan_losses(monkeypatch, calls=set(range(8, 100)))  # from the 2nd update at 300 frames
    with pytest.raises(NonFiniteError, match=r"non-finite loss_qvalue=nan at frame 300"):
        train(tmp_path, "frames.total=400")
    ckpts = list_checkpoints(tmp_path / "checkpoints")
    assert [p.name for p in ckpts] == ["step_0000000200"]
    state, _ = checkpoint.load_checkpoint(tmp_path / "checkpoints")
    assert all(torch.isfinite(v).all() for v in state["loss"].values() if v.is_floating_point())


def test_skipped_nonfinite_updates_make_no_step_and_the_limit_stops(tmp_path, monkeypatch):
    _nan_losses(monkeypatch, calls={4, 5})
    summary = train(tmp_path / "a", "guard.skip_nonfinite=2")
    assert summary["updates"] == 9 - 2 and summary["frames"] == 300
    _nan_losses(monkeypatch, calls={4, 5, 6})
    with pytest.raises(NonFiniteError, match=r"after 3 non-finite update\(s\) in a row"):
        train(tmp_path / "b", "guard.skip_nonfinite=2")


def test_a_nonfinite_parameter_is_never_checkpointed(tmp_path, monkeypatch):
    step = builders.Updater.step

    def corrupting(self, batch):
        metrics = step(self, batch)
        if self.num_updates == 6:  # the last update before the checkpoint at 200 frames
            with torch.no_grad():
                dict(self.agent.loss.named_parameters())["log_alpha"].fill_(float("inf"))
        return metrics

    monkeypatch.setattr(builders.Updater, "step", corrupting)
    with pytest.raises(NonFiniteError, match=r"non-finite parameter log_alpha \(inf\) at frame 200"):
        train(tmp_path)
    assert latest_checkpoint(tmp_path / "checkpoints").name == "step_0000000100"


# --- signals


def _wait_for_checkpoint(run_dir: Path, pid: int, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while not (run_dir / "checkpoints" / "latest").exists():
        assert time.monotonic() < deadline, "no checkpoint appeared"
        assert os.waitpid(pid, os.WNOHANG)[0] == 0, "the run ended early"
        time.sleep(0.05)


def test_sigterm_through_the_cli_writes_a_checkpoint_and_exits_143(tmp_path):
    run_dir = tmp_path / "run"
    cmd = [sys.executable, str(ROOT / "recipes" / "train.py"), *TINY, "frames.total=100000",
           f"hydra.run.dir={run_dir}"]  # fmt: skip
    env = dict(os.environ, OMP_NUM_THREADS="1")
    log = tmp_path / "out.log"  # a file, not a pipe: an unread pipe that fills would block the run
    with open(log, "w") as sink:
        proc = subprocess.Popen(cmd, stdout=sink, stderr=subprocess.STDOUT, text=True, env=env)
        _wait_for_checkpoint(run_dir, proc.pid, timeout=300)  # generous: a loaded machine
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=300)
    out = log.read_text()
    assert proc.returncode == 143, out[-2000:]
    assert "received SIGTERM" in out and "stopped at" in out
    state, _ = checkpoint.load_checkpoint(run_dir / "checkpoints")
    assert f"stopped at {state['frames']} frames" in out
    resumed = train(run_dir, "resume=true", f"frames.total={state['frames'] + 100}")
    assert resumed["frames"] == state["frames"] + 100


def test_sigint_stops_with_130_and_a_second_signal_exits_at_once(tmp_path):
    for name, second in (("sigint", False), ("twice", True)):
        run_dir, log = tmp_path / name, tmp_path / f"{name}.log"
        pid = os.fork()
        if pid == 0:
            forked_body(run_dir, log, slow_saves=second)
        _wait_for_checkpoint(run_dir, pid)
        os.kill(pid, signal.SIGINT if not second else signal.SIGTERM)
        if second:  # once the first one is handled (identical pending signals would merge)
            deadline = time.monotonic() + 60
            while "received SIGTERM" not in log.read_text():
                assert time.monotonic() < deadline
                time.sleep(0.02)
            os.kill(pid, signal.SIGTERM)
        code = _wait(pid, 120)
        text = log.read_text()
        if second:
            assert code == 143 and "received SIGTERM again: exiting now" in text, text[-2000:]
            assert "stopped at" not in text  # it did not wait for the checkpoint
        else:
            assert code == 130 and "received SIGINT" in text and "stopped at" in text, text[-2000:]
            state, _ = checkpoint.load_checkpoint(run_dir / "checkpoints")
            assert f"stopped at {state['frames']} frames" in text


def forked_body(run_dir: Path, log: Path, slow_saves: bool = False) -> None:
    """The body of a forked child that trains until a signal stops it (never returns)."""
    code = 1
    try:
        out = open(log, "w", buffering=1)
        os.dup2(out.fileno(), 1)
        sys.stdout = sys.stderr = out
        torch.set_num_threads(1)
        if slow_saves:  # a checkpoint that takes long enough for a second signal to arrive
            save = loop.save_checkpoint
            loop.save_checkpoint = lambda *a, **k: (time.sleep(1.0), save(*a, **k))[1]
        train(run_dir, "frames.total=100000")
        code = 0
    except SystemExit as err:
        code = err.code
    except BaseException:  # noqa: BLE001
        traceback.print_exc()
    finally:
        sys.stdout.flush()
        os._exit(code)


# --- crafted payloads and damaged files


class Payload:
    """A pickle that, if it were unpickled, would create a file (``open(path, "w")``)."""

    def __init__(self, path: Path):
        self.path = path

    def __reduce__(self):
        return (open, (str(self.path), "w"))


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished tiny run that keeps 2 checkpoints (at 200 and 300 frames)."""
    run_dir = tmp_path_factory.mktemp("finished")
    train(run_dir, "checkpoint.keep=2")
    return run_dir


def _copy(run_dir: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "run"
    shutil.copytree(run_dir, dst)
    return dst


def _evaluate_run(cfg):
    spec = importlib.util.spec_from_file_location("recipe_eval_rel", ROOT / "recipes" / "evaluate.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.run(cfg)


def test_crafted_payloads_never_run(tmp_path, finished):
    run_dir = _copy(finished, tmp_path)
    ckpts = run_dir / "checkpoints"
    latest = latest_checkpoint(ckpts)
    older = ckpts / "step_0000000200"
    marker = tmp_path / "pwned"
    torch.save({"config": {}, "loss": Payload(marker)}, latest / "state.pt")
    # TorchRL's buffer dump would unpickle this one; ours never reads it
    (older / "buffer" / "prefetch.pkl").write_bytes(pickle.dumps(Payload(marker)))
    # loading falls back to the older checkpoint, with a warning; the payloads never run
    with pytest.warns(UserWarning, match="weights_only=True refused it"):
        state, path = checkpoint.load_checkpoint(ckpts)
    assert path == older and state["frames"] == 200 and not marker.exists()
    with pytest.raises(CheckpointError, match="nothing in it was run"):
        _evaluate_run(compose_eval(f"ckpt_path={latest}"))
    assert not marker.exists()
    # a crafted buffer file (its size in meta.json made to match): no readable checkpoint is left
    buffer = older / "buffer"
    torch.save({"storage": Payload(marker), "writer": {}}, buffer / "buffer.pt")
    meta = json.loads((buffer / "meta.json").read_text())
    (buffer / "meta.json").write_text(json.dumps(meta | {"bytes": (buffer / "buffer.pt").stat().st_size}))
    with pytest.raises(CheckpointError, match="no readable checkpoint"):
        train(run_dir, "resume=true", "checkpoint.keep=2")
    assert not marker.exists()


def compose_eval(*overrides):
    return config(*overrides, name="evaluate")


@pytest.mark.parametrize("damage", ["empty", "truncated", "garbage", "no_buffer", "short_buffer"])
def test_a_damaged_latest_checkpoint_falls_back_to_the_previous_one(tmp_path, finished, damage):
    run_dir = _copy(finished, tmp_path)
    latest = latest_checkpoint(run_dir / "checkpoints")
    state_pt, buffer_pt = latest / "state.pt", latest / "buffer" / "buffer.pt"
    if damage == "empty":
        state_pt.write_bytes(b"")
    elif damage == "truncated":
        state_pt.write_bytes(state_pt.read_bytes()[:1000])
    elif damage == "garbage":
        state_pt.write_bytes(os.urandom(4096))
    elif damage == "no_buffer":
        shutil.rmtree(latest / "buffer")
    else:
        buffer_pt.write_bytes(buffer_pt.read_bytes()[:-10])
    ckpts = run_dir / "checkpoints"
    with pytest.warns(UserWarning, match="skipped an unreadable checkpoint"):
        if damage == "truncated":  # one of them through a whole resumed run
            assert train(run_dir, "resume=true", "checkpoint.keep=2")["frames"] == 300
            assert (ckpts / f".{latest.name}.unreadable").is_dir()  # set aside, never rotated in
            assert [p.name for p in list_checkpoints(ckpts)] == ["step_0000000200", "step_0000000300"]
        else:
            buffer = builders.make_replay_buffer(size=10000, num_slices=4, slice_len=8)
            assert checkpoint.load_checkpoint(ckpts, buffer)[0]["frames"] == 200
            assert len(buffer) == 200  # filled from the older checkpoint
    # with nothing to fall back to, a clear error
    for ckpt in list_checkpoints(run_dir / "checkpoints"):
        (ckpt / "state.pt").write_bytes(b"")
    with pytest.raises(CheckpointError, match=r"no readable checkpoint(.|\n)*is empty"):
        train(run_dir, "resume=true", "checkpoint.keep=2")


# --- a resume that checks


def test_resume_modes(tmp_path, finished):
    with pytest.raises(FileNotFoundError, match="resume=true but there is no checkpoint"):
        train(tmp_path / "empty", "resume=true")
    assert not (tmp_path / "empty").exists()
    with pytest.raises(FileExistsError, match="already holds a checkpoint"):
        train(finished, "resume=false")
    summary = train(tmp_path / "auto", "resume=auto", "frames.total=100")
    assert summary["frames"] == 100  # nothing to resume: a fresh start
    summary = train(tmp_path / "auto", "resume=auto", "frames.total=200")
    assert summary["frames"] == 200 and len(summary["history"]["losses"]) == 6


def test_resume_refuses_changed_sizes_env_algorithm_and_seed(finished):
    with pytest.raises(ValueError) as err:
        train(finished, "resume=true", "checkpoint.keep=2", "seed=3", "encoder.hidden_size=8",
              "env=CartPole-V", "algo.alpha_init=0.1")  # fmt: skip
    message = str(err.value)
    for key in ("seed: 0 (saved) -> 3", "encoder.hidden_size: 16 (saved) -> 8", "env.name:",
                "algo.alpha_init: 0.2 (saved) -> 0.1"):  # fmt: skip
        assert key in message, message


def test_a_changed_learning_rate_reaches_the_optimizer(tmp_path, finished):
    run_dir = _copy(finished, tmp_path)
    train(run_dir, "resume=true", "checkpoint.keep=2", "frames.total=400", "optim.lr=1e-3")
    state, _ = checkpoint.load_checkpoint(run_dir / "checkpoints")
    rates = {g["name"]: g["lr"] for g in state["optimizer"]["param_groups"]}
    assert rates["actor"] == rates["critic"] == 1e-3 and rates["alpha"] == 3e-4
    assert state["config"]["optim"]["lr"] == 1e-3


def test_everything_written_loads_with_weights_only(tmp_path, finished):
    for path in finished.rglob("*.pt"):
        torch.load(path, weights_only=True)
    assert not list(finished.rglob("*.pkl"))
    run_dir = _copy(finished, tmp_path)
    result = _evaluate_run(compose_eval(f"ckpt_path={run_dir}", "episodes=1"))
    assert result["checkpoint"].endswith("step_0000000300")
    assert (run_dir / "evaluation.json").is_file()  # the run folder, not checkpoints/ or the cwd
    assert not list((run_dir / "checkpoints").rglob("evaluation.json"))
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        hydra_cfg = compose("evaluate", overrides=["ckpt_path=x"], return_hydra_config=True).hydra
    assert "file" not in hydra_cfg.job_logging.handlers  # no evaluate.log in the cwd
