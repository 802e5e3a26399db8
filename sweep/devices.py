"""JAX set-up for a run: platform, precision, the persistent compilation cache, device facts."""
from __future__ import annotations

import os
from pathlib import Path

from .errors import InputError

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
