"""Training checkpoints: a run killed with SIGKILL and resumed ends bit-identical to an uninterrupted run.

``train`` is a tiny but complete training loop (conv + BatchNorm + dropout, AdamW, cosine LR schedule,
batches drawn from a seeded ``np.random.Generator``, augmentations drawing from Python's ``random`` and
numpy's legacy global RNG) that checkpoints every 7 steps and at the end. A child process imports it from
this file, runs it and SIGKILLs itself right after writing the step-14 checkpoint.

Legacy ``np.random.*`` calls are deliberate: numpy's global state is one of the streams a resume restores.
"""

# ruff: noqa: NPY002

from __future__ import annotations

import math
import os
import random
import signal
import subprocess
import sys
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch import nn

from einexus.errors import DataError
from einexus.train.checkpointing import (
    CHECKPOINT_KEYS,
    ConfigMismatch,
    RngState,
    load_checkpoint,
    resume_or_start,
    save_checkpoint,
    set_aside,
)

HERE = Path(__file__).resolve().parent
CONFIG = {
    "steps": 30,
    "every": 7,
    "batch": 16,
    "optim": {"lr": 3e-3, "weight_decay": 0.05},
    "model": {"dropout": 0.3},
}
CKPT = "checkpoint.pt"
RUN_ID = "0123456789abcdef"


class TinyNet(nn.Module):
    """Conv, BatchNorm (running statistics are state) and dropout (draws from torch's CPU RNG)."""

    def __init__(self, width: int = 8, dropout: float = 0.3):
        super().__init__()
        self.conv = nn.Conv2d(1, width, 3, padding=1)
        self.bn = nn.BatchNorm2d(width)
        self.drop = nn.Dropout(dropout)
        self.head = nn.Linear(width, 3)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = torch.relu(self.bn(self.conv(x))).mean(dim=(2, 3))
        return self.head(self.drop(x))


def build(config: Mapping = CONFIG, width: int = 8):
    model = TinyNet(width, config["model"]["dropout"])
    optimizer = torch.optim.AdamW(model.parameters(), **config["optim"])
    scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=config["steps"])
    return model, optimizer, scheduler


def draw_batch(rng: np.random.Generator, size: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Batch from the generator; a flip from Python's ``random`` and noise from numpy's legacy global RNG."""
    x = rng.standard_normal((size, 1, 8, 8), dtype=np.float32)
    y = rng.integers(0, 3, size)
    if random.random() < 0.5:
        x = x[..., ::-1]
    x = x + np.random.normal(0.0, 0.05, x.shape).astype(np.float32)
    return torch.from_numpy(np.ascontiguousarray(x)), torch.from_numpy(y)


PERTURB = {  # one extra draw from one stream right after resuming: the run must then diverge
    "python": lambda rng: random.random(),
    "numpy_legacy": lambda rng: np.random.random(),
    "generator": lambda rng: rng.random(),
    "torch": lambda rng: torch.rand(1),
}


def train(workdir, stop_after=None, *, sigkill=False, perturb=None):
    """Train (or resume) in ``workdir`` up to ``CONFIG["steps"]``; stop after the ``stop_after`` checkpoint.

    ``sigkill=True`` kills the process right after that checkpoint is written (a real SIGKILL mid-run).
    """
    workdir = Path(workdir)
    total, every = CONFIG["steps"], CONFIG["every"]
    assert stop_after is None or stop_after % every == 0 or stop_after == total
    deterministic, threads = torch.are_deterministic_algorithms_enabled(), torch.get_num_threads()
    torch.use_deterministic_algorithms(True)  # as deterministic_algorithms() does for einexus' own loops
    torch.set_num_threads(
        1
    )  # results depend on the thread count (1 vs 2 differ here); also fast on busy CPUs
    try:
        random.seed(0)
        np.random.seed(0)
        torch.manual_seed(0)
        rng = np.random.default_rng(0)
        model, optimizer, scheduler = build()
        start = resume_or_start(workdir / CKPT, model, optimizer, scheduler, CONFIG, rng)
        if perturb is not None:
            PERTURB[perturb](rng)
        model.train()
        for step in range(start + 1, total + 1):
            x, y = draw_batch(rng, CONFIG["batch"])
            loss = F.cross_entropy(model(x), y)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            scheduler.step()
            if step % every == 0 or step == total:
                save_checkpoint(
                    workdir / CKPT, model, optimizer, scheduler, CONFIG, step // 10, step, rng, RUN_ID
                )
                if step == stop_after:
                    if sigkill:
                        os.kill(os.getpid(), signal.SIGKILL)
                    break
        return model, optimizer, scheduler
    finally:
        torch.use_deterministic_algorithms(deterministic)
        torch.set_num_threads(threads)


def assert_identical(a, b, where="checkpoint"):
    """Recursive equality; tensors bit-identical (same dtype, shape and values)."""
    if isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b), where
    elif isinstance(a, Mapping):
        assert isinstance(b, Mapping) and list(a) == list(b), f"{where}: {list(a)} != {list(b)}"
        for key in a:
            assert_identical(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, (list, tuple)):
        assert isinstance(b, (list, tuple)) and len(a) == len(b), where
        for index, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_identical(x, y, f"{where}[{index}]")
    elif isinstance(a, float) and math.isnan(a):
        assert isinstance(b, float) and math.isnan(b), where
    else:
        assert type(a) is type(b) and a == b, f"{where}: {a!r} != {b!r}"


def read(path: Path) -> dict:
    return torch.load(path, map_location="cpu", weights_only=True)


@pytest.fixture(autouse=True)
def keep_global_rng():
    """The tests reseed and restore the global RNGs; give the rest of the session its own states back."""
    state = RngState.capture()
    yield
    state.restore()


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory) -> Path:
    """Working directory of one uninterrupted 30-step run."""
    work = tmp_path_factory.mktemp("uninterrupted")
    state = RngState.capture()
    train(work)
    state.restore()
    return work


# --- exact resumption ---------------------------------------------------------------------------------------


def test_sigkilled_run_resumes_bit_identical(uninterrupted, tmp_path):
    code = (
        f"import sys; sys.path.insert(0, {str(HERE)!r}); import test_checkpointing as t; "
        f"t.train({str(tmp_path)!r}, stop_after=14, sigkill=True)"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=tmp_path
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr[-3000:]
    assert sorted(p.name for p in tmp_path.iterdir()) == [CKPT]
    assert read(tmp_path / CKPT)["step"] == 14

    model, optimizer, scheduler = train(tmp_path)

    reference = read(uninterrupted / CKPT)
    resumed = read(tmp_path / CKPT)
    assert resumed["step"] == reference["step"] == 30
    reference_model = reference["model"]
    assert list(model.state_dict()) == list(reference_model)
    for key, value in model.state_dict().items():  # BatchNorm running stats and num_batches_tracked included
        assert torch.equal(value, reference_model[key]), key
    assert_identical(optimizer.state_dict(), reference["optimizer"], "optimizer")
    assert_identical(scheduler.state_dict(), reference["scheduler"], "scheduler")
    assert_identical(resumed, reference)  # the whole final checkpoint, RNG states included


@pytest.mark.parametrize("perturb", [None, *PERTURB])
def test_every_rng_stream_is_restored(uninterrupted, tmp_path, perturb):
    """In-process stop at 14 and resume: identical; one extra draw from any stream after resuming: not."""
    train(tmp_path, stop_after=14)
    assert read(tmp_path / CKPT)["step"] == 14
    model, _, _ = train(tmp_path, perturb=perturb)
    reference = read(uninterrupted / CKPT)["model"]
    same = all(torch.equal(value, reference[key]) for key, value in model.state_dict().items())
    assert same is (perturb is None)


def test_resume_after_the_end_trains_no_further(uninterrupted):
    before = (uninterrupted / CKPT).read_bytes()
    model, _, _ = train(uninterrupted)
    assert (uninterrupted / CKPT).read_bytes() == before
    for key, value in read(uninterrupted / CKPT)["model"].items():
        assert torch.equal(model.state_dict()[key], value)


# --- file format --------------------------------------------------------------------------------------------


def test_checkpoint_loads_weights_only_with_its_metadata(uninterrupted):
    ckpt = read(uninterrupted / CKPT)  # weights_only=True: tensors and plain containers only
    assert tuple(ckpt) == CHECKPOINT_KEYS
    model, optimizer, scheduler = build()
    rng = np.random.default_rng(123)
    meta = load_checkpoint(uninterrupted / CKPT, model, optimizer, scheduler, rng, config=CONFIG)
    assert meta == {"epoch": 3, "step": 30, "config": CONFIG, "mlflow_run_id": RUN_ID, "extra": None}
    assert rng.bit_generator.state == ckpt["rng_state"]["generator"]  # PCG64's state holds no arrays
    assert_identical(scheduler.state_dict(), ckpt["scheduler"])


@pytest.mark.parametrize(
    "bit_generator", [np.random.PCG64, np.random.MT19937, np.random.Philox, np.random.SFC64]
)
def test_rng_state_round_trips_through_a_weights_only_file(tmp_path, bit_generator):
    rng = np.random.Generator(bit_generator(7))
    rng.standard_normal(3)  # PCG64 / Philox keep a buffered state; make sure it is carried
    random.gauss(0, 1)  # leaves a cached gauss_next in Python's state
    np.random.standard_normal()  # and a cached gaussian in numpy's legacy state
    torch.save(RngState.capture(rng).to_dict(), tmp_path / "rng.pt")

    def draws():
        return (random.random(), random.gauss(0, 1), np.random.random(), np.random.standard_normal(),
                rng.random(), rng.integers(0, 2**62), torch.rand(2).tolist())  # fmt: skip

    first = draws()
    random.seed(1)
    np.random.seed(1)
    torch.manual_seed(1)
    rng = np.random.Generator(bit_generator(8))
    RngState.from_dict(torch.load(tmp_path / "rng.pt", weights_only=True)).restore(rng)
    assert draws() == first


# --- failures -----------------------------------------------------------------------------------------------


def saved(tmp_path: Path, config: Mapping = CONFIG, step: int = 7) -> Path:
    model, optimizer, scheduler = build()
    path = tmp_path / CKPT
    save_checkpoint(path, model, optimizer, scheduler, dict(config), 0, step, np.random.default_rng(0), None)
    return path


def one_line_error(path: Path, **kwargs) -> str:
    model, optimizer, scheduler = build(**kwargs.pop("build", {}))
    with pytest.raises(DataError) as caught:
        load_checkpoint(path, model, optimizer, scheduler, np.random.default_rng(0), **kwargs)
    message = str(caught.value)
    assert "\n" not in message and str(path) in message
    return message


@pytest.mark.parametrize("keep", [0.0, 0.01, 0.5, 0.99])
def test_truncated_checkpoint_is_one_line(tmp_path, keep):
    path = saved(tmp_path)
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])
    assert "not a readable PyTorch checkpoint" in one_line_error(path)


def test_missing_file_is_a_fresh_start_but_a_corrupt_one_is_an_error(tmp_path):
    model, optimizer, scheduler = build()
    assert (
        resume_or_start(tmp_path / CKPT, model, optimizer, scheduler, CONFIG, np.random.default_rng(0)) == 0
    )
    (tmp_path / CKPT).write_bytes(b"not a checkpoint")
    with pytest.raises(DataError, match="not a readable PyTorch checkpoint"):
        resume_or_start(tmp_path / CKPT, model, optimizer, scheduler, CONFIG, np.random.default_rng(0))


@pytest.mark.parametrize(
    "key", ["model", "optimizer", "scheduler", "config", "step", "rng_state", "rng_state.python"]
)
def test_missing_key_is_named(tmp_path, key):
    path = saved(tmp_path)
    ckpt = read(path)
    *parents, last = key.split(".")
    target = ckpt
    for parent in parents:
        target = target[parent]
    del target[last]
    torch.save(ckpt, path)
    assert f"lacks key '{key}'" in one_line_error(path)


@pytest.mark.parametrize(
    ("change", "key"),
    [
        ({"model": {"dropout": 0.5}}, "model.dropout"),
        ({"optim": {"lr": 3e-3, "weight_decay": 0.0}}, "optim.weight_decay"),
        ({"steps": 40}, "steps"),
        ({"seed": 1}, "seed"),
    ],
)
def test_config_mismatch_names_the_first_differing_key(tmp_path, change, key):
    path = saved(tmp_path)
    model, optimizer, scheduler = build()
    before = {k: v.clone() for k, v in model.state_dict().items()}
    current = {**CONFIG, **change}
    with pytest.raises(ConfigMismatch) as caught:
        load_checkpoint(path, model, optimizer, scheduler, np.random.default_rng(0), config=current)
    message = str(caught.value)
    assert f"different config: key '{key}'" in message and str(path) in message and "\n" not in message
    assert caught.value.key == key
    assert all(torch.equal(v, before[k]) for k, v in model.state_dict().items())  # checked before loading


def test_a_checkpoint_of_another_config_is_set_aside_and_training_starts_from_step_0(
    uninterrupted, tmp_path, caplog
):
    stale = saved(tmp_path, {**CONFIG, "optim": {"lr": 1e-2, "weight_decay": 0.05}}, step=14)
    before = stale.read_bytes()
    model, _, _ = train(tmp_path)  # resume_or_start under CONFIG
    moved = tmp_path / f"{CKPT}.stale"
    assert sorted(p.name for p in tmp_path.iterdir()) == [CKPT, moved.name]
    assert moved.read_bytes() == before  # renamed whole, not rewritten
    reference = read(uninterrupted / CKPT)
    assert read(tmp_path / CKPT)["config"] == CONFIG
    for key, value in model.state_dict().items():  # 30 steps from the seeded start, not 16 from step 14
        assert torch.equal(value, reference["model"][key]), key
    [record] = [r for r in caplog.records if r.name == "einexus.train.checkpointing"]
    line = record.getMessage()
    assert record.levelname == "WARNING" and "\n" not in line
    assert line.startswith(f"{tmp_path / CKPT}: ") and "key 'optim.lr' is 0.01 in the checkpoint" in line
    assert f"moved to {moved}" in line and "starts from step 0" in line


def test_set_aside_never_replaces_an_earlier_stale_checkpoint(tmp_path):
    path = tmp_path / CKPT
    for text in ("first", "second", "third"):
        path.write_text(text)
        set_aside(path)
    assert not path.exists()
    assert [(tmp_path / f"{CKPT}{suffix}").read_text() for suffix in (".stale", ".stale.2", ".stale.3")] == [
        "first",
        "second",
        "third",
    ]


def test_config_comparison_is_yaml_like(tmp_path):
    config = {**CONFIG, "sizes": (8, 16), "scale": 1}
    path = saved(tmp_path, config)
    model, optimizer, scheduler = build()
    load_checkpoint(path, model, optimizer, scheduler, config={**config, "sizes": [8, 16], "scale": 1.0})
    with pytest.raises(DataError, match="key 'scale'"):
        load_checkpoint(path, model, optimizer, scheduler, config={**config, "scale": True})


def test_model_that_does_not_fit_is_one_line(tmp_path):
    path = saved(tmp_path)
    assert "key 'conv.weight' has shape" in one_line_error(path, build={"width": 4})


def test_non_plain_config_is_refused_before_writing(tmp_path):
    model, optimizer, scheduler = build()
    with pytest.raises(TypeError, match=r"config\.root is a PosixPath|config\.root is a WindowsPath"):
        save_checkpoint(tmp_path / CKPT, model, optimizer, scheduler, {"root": tmp_path}, 0, 1, None, None)
    assert list(tmp_path.iterdir()) == []


def test_save_is_atomic_and_a_failed_save_keeps_the_previous_checkpoint(tmp_path, monkeypatch):
    path = saved(tmp_path, step=7)
    assert sorted(p.name for p in tmp_path.iterdir()) == [CKPT]  # no temporary file left
    before = path.read_bytes()

    def broken_save(obj, f, *args, **kwargs):
        f.write(b"half a checkpoint")
        raise OSError("No space left on device")

    monkeypatch.setattr(torch, "save", broken_save)
    with pytest.raises(OSError, match="No space left"):
        saved(tmp_path, step=14)
    monkeypatch.undo()
    assert sorted(p.name for p in tmp_path.iterdir()) == [CKPT]
    assert path.read_bytes() == before
    model, optimizer, scheduler = build()
    assert load_checkpoint(path, model, optimizer, scheduler)["step"] == 7


def test_cuda_states_are_captured_and_restored_per_device(monkeypatch):
    """Without a GPU: fake torch.cuda to check one state per device, and that a count mismatch warns."""
    states = {0: torch.tensor([1, 2], dtype=torch.uint8), 1: torch.tensor([3, 4], dtype=torch.uint8)}
    restored = {}
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: len(states))
    monkeypatch.setattr(torch.cuda, "get_rng_state_all", lambda: [states[i] for i in sorted(states)])
    monkeypatch.setattr(torch.cuda, "set_rng_state", lambda state, index: restored.__setitem__(index, state))
    captured = RngState.from_dict(RngState.capture().to_dict())
    assert [s.tolist() for s in captured.cuda] == [[1, 2], [3, 4]]
    captured.restore()
    assert {i: s.tolist() for i, s in restored.items()} == {0: [1, 2], 1: [3, 4]}
    restored.clear()
    del states[1]
    with pytest.warns(UserWarning, match="2 CUDA device"):
        captured.restore()
    assert list(restored) == [0]
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.warns(UserWarning, match="CUDA is not available"):
        captured.restore()


def test_every_training_loop_runs_with_deterministic_kernels_and_restores_the_setting():
    from einexus.train.checkpointing import deterministic_algorithms
    from einexus.train.image_extractor import train_image_extractor
    from einexus.train.lfd import train_student
    from einexus.train.lightglue import train_lightglue
    from einexus.train.reconstruction import train_reconstructor

    seen = []

    @deterministic_algorithms()
    def probe() -> None:
        seen.append(
            (
                torch.are_deterministic_algorithms_enabled(),
                torch.is_deterministic_algorithms_warn_only_enabled(),
            )
        )

    before = (
        torch.are_deterministic_algorithms_enabled(),
        torch.is_deterministic_algorithms_warn_only_enabled(),
    )
    probe()
    probe()
    assert seen == [(True, True), (True, True)]
    assert (
        torch.are_deterministic_algorithms_enabled(),
        torch.is_deterministic_algorithms_warn_only_enabled(),
    ) == before
    for train in (train_image_extractor, train_student, train_lightglue, train_reconstructor):
        assert hasattr(train, "__wrapped__"), f"{train.__name__} is not under deterministic_algorithms()"
