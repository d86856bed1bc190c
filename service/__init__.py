"""The catgait service: REST API, job runner, storage and command line."""

# first, so the floating-point profile is in the environment before anything loads numpy or torch
# (catgait_core.numerics says why); the console script `catgait` enters here
import catgait_core  # noqa: F401
