"""What machine a benchmark ran on: CPU model and cores, GPU, Jetson model and power mode, library versions.

A latency number means nothing without this. On a Jetson the power mode (``nvpmodel -q``) and whether the clocks
are pinned (``jetson_clocks --show``, which needs root) change latency by 2× or more, so both are recorded as
printed by the tools; where a tool is absent or refuses, the field says so instead of guessing.
"""

from __future__ import annotations

import os
import platform
import shutil
import subprocess
from dataclasses import asdict, dataclass, field
from pathlib import Path

#: Seconds a probing command may take (nvidia-smi on a busy GPU can be slow).
PROBE_TIMEOUT_S = 5.0
_JETSON_MODEL_FILE = Path("/proc/device-tree/model")
_TEGRA_RELEASE_FILE = Path("/etc/nv_tegra_release")


@dataclass(frozen=True)
class MachineInfo:
    """The benchmark machine.

    Attributes:
        cpu_model: from ``/proc/cpuinfo`` (``model name``, or ``Hardware``/``Model`` on ARM) or ``platform``.
        cpu_cores: logical CPUs this process may use (affinity), and ``cpu_cores_total`` in the machine.
        load_average: 1/5/15-minute load when the benchmark started (a shared machine is noisy).
        gpu: CUDA device name via torch, or ``nvidia-smi``; ``""`` when none.
        jetson_model: ``/proc/device-tree/model`` on a Jetson; ``""`` elsewhere.
        l4t_release: first line of ``/etc/nv_tegra_release`` (the L4T version that maps to a JetPack release).
        nvpmodel: ``nvpmodel -q`` output, or why it is unavailable.
        jetson_clocks: ``jetson_clocks --show`` output (first lines), or why it is unavailable.
        versions: python, numpy, torch, onnxruntime, opencv, tensorrt (when importable).
    """

    cpu_model: str
    cpu_cores: int
    cpu_cores_total: int
    load_average: tuple[float, float, float] | None
    platform: str
    gpu: str = ""
    jetson_model: str = ""
    l4t_release: str = ""
    nvpmodel: str = ""
    jetson_clocks: str = ""
    versions: dict[str, str] = field(default_factory=dict)

    def as_dict(self) -> dict:
        return asdict(self)

    def summary(self) -> str:
        gpu = self.gpu or "no GPU"
        jetson = f", {self.jetson_model}, nvpmodel: {self.nvpmodel.splitlines()[0] if self.nvpmodel else '?'}" \
            if self.jetson_model else ""
        load = f", load {self.load_average[0]:.1f}" if self.load_average else ""
        return f"{self.cpu_model} ({self.cpu_cores}/{self.cpu_cores_total} cores{load}), {gpu}{jetson}"


def _cpu_model() -> str:
    try:
        text = Path("/proc/cpuinfo").read_text(errors="replace")
    except OSError:
        return platform.processor() or platform.machine()
    for key in ("model name", "Hardware", "Model", "cpu model"):
        for line in text.splitlines():
            if line.lower().startswith(key.lower()) and ":" in line:
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def _run(cmd: list[str]) -> str:
    if shutil.which(cmd[0]) is None:
        return f"unavailable ({cmd[0]} not found)"
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=PROBE_TIMEOUT_S, check=False)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"unavailable ({type(exc).__name__})"
    out = (done.stdout or done.stderr).strip()
    return out if done.returncode == 0 else f"unavailable (exit {done.returncode}: {out.splitlines()[0][:120] if out else ''})"


def _gpu() -> str:
    try:
        import torch

        if torch.cuda.is_available():
            return torch.cuda.get_device_name(0)
    except ImportError:
        pass
    if shutil.which("nvidia-smi"):
        out = _run(["nvidia-smi", "--query-gpu=name", "--format=csv,noheader"])
        return "" if out.startswith("unavailable") else out.splitlines()[0]
    return ""


def _versions() -> dict[str, str]:
    import importlib

    out = {"python": platform.python_version()}
    for module, key in (("numpy", "numpy"), ("torch", "torch"), ("onnxruntime", "onnxruntime"), ("cv2", "opencv"),
                        ("onnx", "onnx"), ("tensorrt", "tensorrt")):
        try:
            out[key] = str(importlib.import_module(module).__version__)
        except Exception:  # absent or broken: leave it out
            continue
    return out


def machine_info() -> MachineInfo:
    """Probe this machine (a few subprocess calls on a Jetson; file reads elsewhere)."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count() or 1
    try:
        load = tuple(round(v, 2) for v in os.getloadavg())
    except OSError:
        load = None
    jetson = ""
    if _JETSON_MODEL_FILE.is_file():
        jetson = _JETSON_MODEL_FILE.read_text(errors="replace").strip("\x00\n ")
    is_jetson = "jetson" in jetson.lower() or _TEGRA_RELEASE_FILE.is_file()
    l4t = _TEGRA_RELEASE_FILE.read_text(errors="replace").splitlines()[0] if _TEGRA_RELEASE_FILE.is_file() else ""
    nvp = _run(["nvpmodel", "-q"]) if is_jetson else ""
    clocks = "\n".join(_run(["jetson_clocks", "--show"]).splitlines()[:12]) if is_jetson else ""
    return MachineInfo(cpu_model=_cpu_model(), cpu_cores=cores, cpu_cores_total=os.cpu_count() or cores,
                       load_average=load, platform=platform.platform(), gpu=_gpu(), jetson_model=jetson,
                       l4t_release=l4t, nvpmodel=nvp, jetson_clocks=clocks, versions=_versions())
