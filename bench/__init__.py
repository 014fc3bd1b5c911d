"""bench: what users run, in rooms (measure < store < run < score < show < cost < cli; each imports only below it)."""

try:
    from importlib.metadata import version as _version

    __version__ = _version("dcm-bench")
except Exception:  # not installed (running from a source tree)
    __version__ = "0.1.0"
