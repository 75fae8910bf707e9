"""``xaer bench culture``: verdicts per second, one at a time (the dialogue game) and batched
(the compiled tables), against the paper's dialogue figures of docs/design.md."""

from __future__ import annotations

import time

import numpy as np

from xaer.cultures import load_culture

#: docs/design.md: the paper's reference dialogue, one verdict at a time, on this machine kind.
REFERENCE_VERDICTS_PER_S = {"easy": 155_000, "medium": 101_000, "hard": 92_000}


def bench_culture(name: str, n: int, batch: int, seed: int = 0) -> dict[str, float]:
    """Verdicts/s of ``judge`` on ``n`` random moves and of ``compiled.judge_batch``."""
    culture = load_culture(name)
    rng = np.random.default_rng(seed)
    roads, vehicles = culture.draw_roads(rng, n), culture.draw_vehicles(rng, n)
    speeds = rng.integers(0, 12, n) * 10.0
    moves = [
        (culture.road_dict(r), culture.vehicle_dict(v), float(s))
        for r, v, s in zip(roads, vehicles, speeds, strict=True)
    ]
    start = time.perf_counter()
    compiled = culture.compiled  # built once per culture (judge() then reads its tables)
    build = time.perf_counter() - start
    start = time.perf_counter()
    for road, vehicle, speed in moves:
        culture.judge(road, vehicle, speed)
    single = n / (time.perf_counter() - start)

    big = np.resize(np.arange(n), batch)
    roads, vehicles, speeds = roads[big], vehicles[big], speeds[big]
    compiled.judge_batch(roads[:8], vehicles[:8], speeds[:8])
    start = time.perf_counter()
    compiled.judge_batch(roads, vehicles, speeds)
    batched = batch / (time.perf_counter() - start)
    return {"single": single, "batched": batched, "build_s": build}
