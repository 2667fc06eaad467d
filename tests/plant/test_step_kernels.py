"""The step's helper kernels that were rewritten for speed give exactly the values of their
plain definitions: the PWM instants' sorting network (``sorted``), the encoder's count
without its integer division, the load profile's single scan (``load_at`` and
``next_load_change``). Run compiled (the default) and with ``HIL_JIT=0`` alike."""

from __future__ import annotations

import itertools
import math
import random

from firmware_model.jit import float_buffer, int_buffer
from hil.plant import layout as lay
from hil.plant.inverter import pwm_edges, pwm_times
from hil.plant.pmsm import load_at, load_scan, next_load_change
from hil.plant.sensors import TWO_PI, encoder_count


def test_pwm_times_sort_like_sorted_on_every_duty_pattern() -> None:
    period = 100e-6
    duties = (0.0, 1e-9, 0.25, 0.5, 0.5 + 1e-12, 0.75, 1.0 - 1e-12, 1.0)
    for d_a, d_b, d_c in itertools.product(duties, repeat=3):
        edges = pwm_edges(d_a, d_b, d_c, period)
        assert pwm_times(edges, period) == tuple(sorted([0.0, period, *edges]))
    rng = random.Random(7)
    for _ in range(5000):  # any eight instants, ties included (not only pwm_edges' shape)
        e = [rng.choice([rng.random(), 0.0, 0.5, 1.0]) for _ in range(6)]
        p = rng.choice([rng.random(), 0.5, 1.0])
        assert pwm_times((e[0], e[1], e[2], e[3], e[4], e[5]), p) == tuple(sorted([0.0, p, *e]))


def test_encoder_count_is_the_modular_definition_also_at_the_wrap() -> None:
    rng = random.Random(11)
    angles = [0.0, -0.0, -1e-300, -1e-17, 1e-17, TWO_PI, -TWO_PI, TWO_PI - 1e-16,
              3 * TWO_PI, math.pi, -math.pi]
    angles += [rng.uniform(-200.0, 200.0) for _ in range(20000)]
    for theta in angles:
        for counts in (65536, 4096, 1000, 1):
            expected = math.floor((theta % TWO_PI) / TWO_PI * counts) % counts
            assert encoder_count(theta, counts) == expected, (theta, counts)
    # a tiny negative angle rounds up to a whole turn: the one case the division is for
    assert encoder_count(-1e-17, 65536) == 0


def _profile(rng: random.Random, breakpoints: int) -> tuple[object, object, list[float]]:
    starts = sorted(rng.choice([rng.uniform(0.0, 0.01), round(rng.uniform(0.0, 0.01), 4)])
                    for _ in range(breakpoints))
    f = [0.0] * (lay.LOAD + 3 * breakpoints)
    n = [0] * lay.INT_SIZE
    n[lay.N_LOADS] = breakpoints
    f[lay.T_LOAD0] = rng.choice([0.0, 0.1, -0.2])
    f[lay.T_EXTRA] = rng.choice([0.0, 0.0, 0.05])
    for i, start in enumerate(starts):
        f[lay.LOAD + 3 * i] = start
        f[lay.LOAD + 3 * i + 1] = rng.uniform(-1.0, 1.0)
        f[lay.LOAD + 3 * i + 2] = rng.choice([0.0, rng.uniform(-100.0, 100.0)])
    return float_buffer(f), int_buffer(n), starts


def test_load_scan_gives_load_at_and_next_load_change_in_one_pass() -> None:
    rng = random.Random(3)
    for _ in range(400):
        f, n, starts = _profile(rng, rng.randint(0, 4))
        near = rng.choice(starts) if starts else 0.0
        for t in (rng.uniform(0.0, 0.012), near, near + 5e-13, near - 5e-13, 0.0, 1.0):
            value, slope, after, change = load_scan(f, n, t)
            assert value == load_at(f, n, t)
            assert change == next_load_change(f, n, t)
            assert after == min((s for s in starts if s > t), default=math.inf)
            # the slope is the piece's: its value at t + x is the load at t plus slope * x
            # (to rounding: loads of ~1 N*m, 1e-12 is ~1e4 units of their last place)
            if after > t + 1e-4:
                assert abs(load_at(f, n, t + 1e-4) - value - slope * 1e-4) < 1e-12
