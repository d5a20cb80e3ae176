"""The bottom package: what ``fem`` and ``inverse`` both need and that is neither physics nor
optimisation — the user-input error type, the software version and the zero-phase low-pass."""
