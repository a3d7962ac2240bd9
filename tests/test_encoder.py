"""The encoder model shared by the driver side and the twin."""

import numpy as np
import pytest

from sphbench.instruments.maxon_encoder import (
    COUNTS_PER_TURN,
    QuadratureDecoder,
    Reference,
    count_to_angle,
    direction,
    speed_profile,
)
from sphbench.sim.twins.encoder import encoder_signals


def test_twin_signals_decode_to_the_crank_angle():
    phi = np.concatenate([np.linspace(0, 6 * np.pi, 400_000), np.linspace(6 * np.pi, 5 * np.pi, 60_000)])
    a, b, index = encoder_signals(phi)
    d = QuadratureDecoder()
    counts = d.feed_arrays(a, b, index)
    assert d.illegal == 0
    expected = np.floor(phi / (2 * np.pi) * COUNTS_PER_TURN)
    assert np.max(np.abs(counts - expected)) <= 1
    assert direction(counts[:1000]) == 1 and direction(counts[-1000:]) == -1
    assert count_to_angle(counts[-1]) == pytest.approx(phi[-1], abs=2 * np.pi / COUNTS_PER_TURN)


def test_illegal_transition_is_counted_not_guessed():
    d = QuadratureDecoder()
    for a, b in [(0, 0), (1, 0), (1, 1), (0, 0)]:  # 11 -> 00 skips a state
        d.feed(a, b)
    assert d.illegal == 1 and d.count == 2


def test_scalar_and_vector_decoders_agree():
    rng = np.random.default_rng(1)
    phi = np.cumsum(rng.uniform(-0.5, 1.0, 5000)) * 2 * np.pi / COUNTS_PER_TURN
    a, b, _ = encoder_signals(phi)
    v = QuadratureDecoder().feed_arrays(a, b)
    s = QuadratureDecoder()
    assert [s.feed(x, y) for x, y in zip(a, b)] == list(v)


def test_homing_reference_offsets_the_angle():
    assert count_to_angle(1024, Reference("homing", 1024)) == 0.0
    with pytest.raises(ValueError):
        Reference("laser")


def test_speed_profile_shows_disc_eccentricity():
    # 8 samples a turn of a crank turning uniformly, seen through an eccentric disc
    k = np.arange(8 * 20)
    true_phi = 2 * np.pi * k / 8
    seen = true_phi + 0.01 * np.sin(true_phi)
    ticks = np.round(true_phi / 27.0 * 32768 * 1000).astype(np.int64)  # 27 rad/s, fine ticks
    pos = np.floor(seen / (2 * np.pi) * COUNTS_PER_TURN).astype(np.int64)
    angle, speed = speed_profile(ticks, pos, 32768 * 1000)
    assert angle.size == speed.size == k.size - 1
    assert speed.min() < 27 * 0.995 and speed.max() > 27 * 1.005
