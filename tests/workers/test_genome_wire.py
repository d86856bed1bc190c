"""Genomes cross the wire to the actors as raw bytes: the actor gets the very same float64 values."""

from __future__ import annotations

import numpy as np

from workers.ray_actor import pack_genome, unpack_genome


def test_genome_bytes_round_trip_bit_for_bit() -> None:
    rng = np.random.default_rng(0)
    for x in (rng.normal(size=43), rng.normal(size=2407) * 1e-300,
              np.array([0.0, -0.0, np.nan, np.inf, -np.inf, 5e-324, 1.7976931348623157e308]),
              np.arange(12.0).reshape(3, 4).T[0]):  # a strided view, as a row of a transposed array
        blob = pack_genome(x)
        assert isinstance(blob, bytes)
        back = unpack_genome(blob)
        assert back.dtype == np.float64 and back.flags.writeable and back.shape == (x.size,)
        assert back.tobytes() == np.ascontiguousarray(x, dtype=np.float64).tobytes()
    same = rng.normal(size=5)
    assert unpack_genome(same) is same  # arrays (older callers) pass through
