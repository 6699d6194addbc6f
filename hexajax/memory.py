"""How much memory a job may use, and the one-line refusal when its estimate does not fit."""

from __future__ import annotations

import os

from hexajax.errors import ConfigError


def available() -> int:
    """Bytes available to a job: this process's first device's free memory if it reports one
    (GPU), else the host's available memory."""
    import jax

    stats = getattr(jax.local_devices()[0], "memory_stats", lambda: None)()
    if stats and "bytes_limit" in stats:
        return int(stats["bytes_limit"] - stats.get("bytes_in_use", 0)) * jax.local_device_count()
    return host()


def host() -> int:
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - non-Linux
        return 2**31


def require(need: int, what: str, field: str, fraction: float = 0.5, have: int | None = None):
    """Refuse (one line naming ``field``) a job whose estimate ``need`` [bytes] is above
    ``fraction`` of the available memory."""
    have = available() if have is None else have
    if need > fraction * have:
        raise ConfigError(
            f"{field}: {what}: about {need / 2**30:.1f} GiB needed (estimate), "
            f"{have / 2**30:.1f} GiB available"
        )
