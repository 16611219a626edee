"""Per-step inference of the `interface-aware-map` filter (numpy) against torch eager.

Anchor: torch eager inference of the same model, as a torch deployment would run it each
step: the 10 × 6 window tensor built from the last 10 samples and the filter's previous
command, ``net(x)`` and softmax under ``torch.inference_mode()`` with one thread.

Measured: ``InterfaceAwareMap.step`` on pipeline frames (a 120 Hz simulated sip/puff
session, one new sample per step, the measured action from the standard map), which
includes the numpy inference, Algorithm 1 and the annotations. The bare ``Stream.push``
is printed for information. Rounds alternate (torch, filter, torch, ...) so machine noise
hits both alike; both see the same windows and previous actions, and their probabilities
are compared.

Target: filter median <= 100 µs and >= 3x faster than torch. Printed, never asserted.

    python benchmarks/ia_map_inference.py [--model FILE] [--steps 3000] [--rounds 3]
"""

from __future__ import annotations

import argparse
import gc
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import torch

from assistio.filter import StageContext
from assistio.filters.interface_aware_map import InterfaceAwareMap, InterfaceAwareMapConfig
from assistio.frame import Frame
from assistio.messages import InterfaceAction, InterfaceSample
from assistio.usermodel import modelfile
from assistio.usermodel.dataset import ACTIONS, WINDOW, encode, measure
from assistio.usermodel.model import IntentGRU
from assistio_sims.operators.confusion import prompt_sequence
from assistio_sims.operators.sip_puff import simulate


def model_file(path: str | None, directory: Path) -> Path:
    """The given model, or the default architecture with seeded random weights."""
    if path is not None:
        return Path(path)
    torch.manual_seed(0)
    net = IntentGRU()
    tensors = {k: v.detach().numpy().copy() for k, v in net.state_dict().items()}
    meta = modelfile.describe(hidden=60, layers=3, dropout=0.2, epsilon=0.1, training={})
    return modelfile.save(directory / "bench.safetensors", modelfile.ModelFile(tensors, meta))


def torch_net(path: Path) -> IntentGRU:
    model = modelfile.load(path)
    net = IntentGRU(model.hidden, model.layers).eval()
    net.load_state_dict({k: torch.from_numpy(v) for k, v in model.tensors.items()})
    return net


def frames(pressure: np.ndarray, measured: np.ndarray, start: int) -> list[Frame]:
    out = []
    for k, (p, m) in enumerate(zip(pressure, measured, strict=True), start):
        t = k / 120.0
        sample = InterfaceSample(t, k, np.array([p]))
        out.append(Frame(t, k, sample=sample, action=InterfaceAction(t, ACTIONS[m])))
    return out


def run_filter(stage: InterfaceAwareMap, batch: list[Frame]) -> tuple[list[float], list[int]]:
    times, previous = [], []
    for frame in batch:
        previous.append(stage.previous_action)
        t0 = time.perf_counter()
        stage.step(frame)
        times.append(time.perf_counter() - t0)
    return times, previous


def run_torch(
    net: IntentGRU, pressure: np.ndarray, ends: range, previous: list[int]
) -> tuple[list[float], np.ndarray]:
    times, probs = [], []
    for k, prev in zip(ends, previous, strict=True):
        t0 = time.perf_counter()
        x = torch.from_numpy(encode(pressure[None, k - WINDOW + 1 : k + 1], [prev]))
        with torch.inference_mode():
            p = torch.softmax(net(x), -1)[0].numpy()
        times.append(time.perf_counter() - t0)
        probs.append(p)
    return times, np.array(probs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", help="model file (default: random weights, Table I shape)")
    parser.add_argument("--steps", type=int, default=3000, help="steps per round and side")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    session = simulate(prompt_sequence(args.steps * args.rounds / 120.0 + 5, 0), "moderate", 0)
    pressure = session.pressure.astype(np.float32)
    measured = measure(pressure)
    with tempfile.TemporaryDirectory() as tmp:
        path = model_file(args.model, Path(tmp))
        net = torch_net(path)
        stage = InterfaceAwareMap(InterfaceAwareMapConfig(model=str(path)), name="ia")
        interface = SimpleNamespace(info=SimpleNamespace(channels=("pressure",)))
        stage.setup(StageContext(120.0, None, interface))  # type: ignore[arg-type]
    # Fill the window first so every timed step infers.
    run_filter(stage, frames(pressure[: WINDOW - 1], measured[: WINDOW - 1], 0))
    filter_t: list[float] = []
    torch_t: list[float] = []
    worst = 0.0
    gc.disable()
    for r in range(args.rounds):
        lo = WINDOW - 1 + r * args.steps
        batch = frames(pressure[lo : lo + args.steps], measured[lo : lo + args.steps], lo)
        ends = range(lo, lo + args.steps)
        run_torch(net, pressure, ends[:200], [2] * 200)  # warm up
        t_f, previous = run_filter(stage, batch)
        t_t, p_torch = run_torch(net, pressure, ends, previous)
        p_numpy = stage._model.predict(  # type: ignore[union-attr]
            np.stack([pressure[k - WINDOW + 1 : k + 1] for k in ends]), previous
        )
        worst = max(worst, float(np.abs(p_numpy - p_torch).max()))
        filter_t += t_f
        torch_t += t_t
        print(
            f"round {r + 1}: filter median {1e6 * np.median(t_f):6.1f} us, "
            f"torch median {1e6 * np.median(t_t):6.1f} us"
        )
    gc.enable()
    push = _time_push(stage, pressure)
    f_med, t_med = 1e6 * np.median(filter_t), 1e6 * np.median(torch_t)
    ratio = t_med / f_med
    print(f"steps per side: {len(filter_t)}, one thread for torch {torch.__version__}")
    for name, times in (("torch eager", torch_t), ("interface-aware-map", filter_t)):
        us = 1e6 * np.asarray(times)
        print(
            f"  {name:<20} median {np.median(us):7.1f} us  p90 {np.percentile(us, 90):7.1f} us"
            f"  p99 {np.percentile(us, 99):7.1f} us  mean {us.mean():7.1f} us"
        )
    print(f"  {'Stream.push alone':<20} median {push:7.1f} us (information)")
    print(f"  filter vs torch: {ratio:.1f}x faster; max |p_numpy - p_torch| = {worst:.1e}")
    met = f_med <= 100.0 and ratio >= 3.0
    print(f"target: median <= 100 us and >= 3x faster: {'met' if met else 'NOT met'}")


def _time_push(stage: InterfaceAwareMap, pressure: np.ndarray) -> float:
    stream = stage._model.stream()  # type: ignore[union-attr]
    times = []
    for k, p in enumerate(pressure[:3000]):
        t0 = time.perf_counter()
        stream.push(float(p), 2)
        if k >= WINDOW:
            times.append(time.perf_counter() - t0)
    return 1e6 * float(np.median(times))


if __name__ == "__main__":
    main()
