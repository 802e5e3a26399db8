"""JAX set-up for a run: platform, precision, the persistent compilation cache, device facts."""
from __future__ import annotations

import os
from pathlib import Path

from ..errors import InputError

DEVICE_CHOICES = ("cpu", "gpu")


def cache_dir() -> Path:
    return Path(os.environ.get("SWEEP_CACHE_DIR", Path.home() / ".cache" / "sweep-engine" / "jax"))


def configure(device: str | None = None, precision: str = "float32") -> None:
    """Call before any JAX computation of the run. Idempotent."""
    import jax

    if device not in (None, *DEVICE_CHOICES):
        raise InputError(f"device = {device!r}: must be one of {list(DEVICE_CHOICES)}")
    if device == "cpu" and not _backend_started():
        jax.config.update("jax_platforms", "cpu")
    jax.config.update("jax_enable_x64", precision == "float64")
    path = cache_dir()
    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs",
                      float(os.environ.get("SWEEP_CACHE_MIN_COMPILE_S", "1.0")))
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


def _backend_started() -> bool:
    try:
        from jax._src import xla_bridge

        return bool(xla_bridge._backends)
    except Exception:  # private API moved: assume started, so we never flip platforms under a live backend
        return True


def select_devices(device: str | None = None) -> list:
    """All local devices of the chosen platform (the default backend's when None)."""
    import jax

    if device is None:
        return list(jax.local_devices())
    platform = "cpu" if device == "cpu" else "gpu"
    try:
        devs = jax.local_devices(backend=platform)
    except RuntimeError:
        devs = []
    if not devs:
        have = sorted({d.platform for d in jax.local_devices()})
        raise InputError(f"device = {device!r}: no {device.upper()} is visible to JAX here; available: {have}")
    return devs


def memory_budget_bytes(devices) -> int:
    """Bytes one chunk may use on each device: half of what is free (GPU) or a quarter of free RAM (CPU)."""
    dev = devices[0]
    stats = None
    try:
        stats = dev.memory_stats()
    except Exception:
        stats = None
    if stats and stats.get("bytes_limit"):
        return int(0.5 * (stats["bytes_limit"] - stats.get("bytes_in_use", 0)))
    try:
        with open("/proc/meminfo") as f:
            info = {line.split(":")[0]: int(line.split()[1]) * 1024 for line in f}
        return int(0.25 * info.get("MemAvailable", info["MemTotal"]))
    except (OSError, KeyError, ValueError):
        return 2 << 30


def describe(devices) -> dict:
    dev = devices[0]
    return {"platform": dev.platform, "kind": getattr(dev, "device_kind", ""), "count": len(devices),
            "ids": [d.id for d in devices]}


def jax_flags() -> dict:
    import jax

    return {"x64": bool(jax.config.jax_enable_x64),
            "default_matmul_precision": str(jax.config.jax_default_matmul_precision),
            "platforms": str(jax.config.jax_platforms or ""),
            "compilation_cache_dir": str(jax.config.jax_compilation_cache_dir)}


def versions() -> dict:
    from importlib import metadata
    import platform

    out = {"python": platform.python_version()}
    for pkg in ("sweep-engine", "jax", "jaxlib", "mujoco", "mujoco-mjx", "optax", "numpy", "pandas", "pyarrow"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return out


PROGRAMS_INDEX = "sweep-programs.json"


def program_key(model_name: str, static: dict, chunk_size: int, devices, fingerprint: dict) -> str:
    """Identity of one compiled bucket program on this machine (what the persistent cache keys on)."""
    import hashlib
    import json

    import jax

    d = describe(devices)
    blob = json.dumps([model_name, static, chunk_size, d["count"], d["platform"], d["kind"],
                       bool(jax.config.jax_enable_x64), fingerprint.get("model_code_sha256"),
                       fingerprint.get("versions")], sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:24]


def compiled_before(keys: list[str]) -> list[bool]:
    import json

    try:
        index = json.loads((cache_dir() / PROGRAMS_INDEX).read_text())
    except (OSError, ValueError):
        index = {}
    return [isinstance(index, dict) and k in index for k in keys]


def mark_compiled(keys: list[str]) -> None:
    """Record programs this run compiled (best effort: a lost update only costs a wrong plan hint)."""
    import json
    import time

    path = cache_dir() / PROGRAMS_INDEX
    try:
        index = json.loads(path.read_text())
        index = index if isinstance(index, dict) else {}
    except (OSError, ValueError):
        index = {}
    if all(k in index for k in keys):
        return  # nothing new: leave the cache folder untouched
    index.update({k: time.strftime("%Y-%m-%dT%H:%M:%S") for k in keys})
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        tmp.write_text(json.dumps(index))
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)
