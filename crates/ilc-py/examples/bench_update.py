"""Times one `law.update` from Python at N = 200 on the seed plant, to set beside the Rust
criterion benches `iteration/<law>/200` and `plant/trial/200` (benches/benches/laws.rs: the
same plant, reference, input u = 0.1 sin(0.01 i) and laws). Prints median microseconds of
`update` alone and of one iteration (trial + update), over 15 repeats of 2000 calls.

    python crates/ilc-py/examples/bench_update.py
"""
import statistics
import timeit

import numpy as np

import ilc

N, dt = 200, 0.05
nom = ilc.Nominal(ilc.StateSpace.double_integrator_2d(1.0).discretize(dt), N)
plant = ilc.simulate_plant(ilc.StateSpace.double_integrator_2d(0.8).discretize(dt), N)
t = (np.arange(N) + nom.first_output_step) * dt
theta = 2 * np.pi * t / (N * dt)
r = np.column_stack([np.cos(theta) - 2.0, np.sin(theta)])
u = (0.1 * np.sin(np.arange(2 * N) * 0.01)).reshape(N, 2)
y = plant(u)


def median_us(fn, number=2000, repeat=15):
    times = timeit.repeat(fn, number=number, repeat=repeat)
    return statistics.median(times) / number * 1e6


print(f"plant/trial/200 from Python: {median_us(lambda: plant(u)):.2f} µs")
for name, law in [
    ("qp_lu", ilc.law("qp", nom, solver="lu")),
    ("qp_recursion", ilc.law("qp", nom, solver="recursion")),
    ("lqr", ilc.law("lqr", nom, q=10.0, r=0.1)),
]:
    law.update(u, y, r)  # warm
    up = median_us(lambda: law.update(u, y, r))
    it = median_us(lambda: law.update(u, plant(u), r))
    print(f"{name:<13} update {up:8.2f} µs   iteration (trial + update) {it:8.2f} µs")
