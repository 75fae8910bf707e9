"""The compiled lookup tables agree with the dialogue game everywhere."""

import numpy as np
import pytest

from xaer.cultures import load_culture

CULTURES = [load_culture(n) for n in ("easy", "medium", "hard")]


def _interval_speeds(culture):
    """Speeds covering every interval, including both sides of each threshold."""
    speeds = {-5.0, 0.0, 130.0}
    for t in culture.speed_thresholds:
        speeds |= {t - 0.5, t, t + 0.5}
    return sorted(speeds)


@pytest.mark.parametrize("culture", CULTURES, ids=lambda c: c.name)
def test_compiled_equals_dialogue_on_every_combination(culture):
    compiled = culture.compiled
    n_road, n_vehicle = len(culture.road_properties), len(culture.vehicle_properties)
    combos = np.arange(1 << (n_road + n_vehicle))
    roads = (combos[:, None] >> np.arange(n_road)) & 1 == 1
    vehicles = (combos[:, None] >> (n_road + np.arange(n_vehicle))) & 1 == 1
    for speed in _interval_speeds(culture):
        ok, expl = compiled.judge_batch(roads, vehicles, np.full(len(combos), speed))
        interval = int(compiled.speed_intervals(np.array([speed]))[0])
        for c in combos:
            # the dialogue game itself, not judge() (which reads the tables)
            holds = culture.holding(culture.road_dict(roads[c]), culture.vehicle_dict(vehicles[c]),
                                    speed)
            verdict = culture.verdict_from_mask(holds)
            assert ok[c] == verdict.ok
            assert compiled.explanations[expl[c]] == verdict.explanation
            assert compiled.verdict(int(c), interval) == verdict


def test_every_speed_interval_is_covered():
    for culture in CULTURES:
        intervals = culture.compiled.speed_intervals(np.array(_interval_speeds(culture)))
        assert set(intervals.tolist()) == set(range(culture.compiled.n_intervals))


def test_explanation_masks_match_keys():
    hard = CULTURES[2].compiled
    for eid, keys in enumerate(hard.explanations):
        mask = int(hard.explanation_masks[eid])
        assert {hard.culture.arguments[i] for i in range(64) if mask >> i & 1} == set(keys)
    assert hard.explanations[0] == ()


def test_ticket_arguments_are_exactly_those_in_ticket_explanations():
    easy = CULTURES[0].compiled
    assert easy.ticket_arguments == ("is_motorway", "has_stop_sign")
    hard = CULTURES[2].compiled
    assert "tasked_emergency_vehicle" not in hard.ticket_arguments
    assert "motorway_below_30" in hard.ticket_arguments


def test_too_large_cultures_are_judged_without_tables():
    from xaer.cultures import parse_culture

    props = "\n".join(f"  P{i}: {{p: 0.5}}" for i in range(25))
    text = (f"name: big\nroad_properties:\n{props}\nvehicle_properties: {{}}\narguments:\n"
            "  no_ticket: {motion: true}\n  p0: {road: [P0]}\nattacks:\n  - [p0, no_ticket]\n")
    big = parse_culture(text)
    assert not big.compilable
    assert not big.judge({"P0": True}, {}, 5).ok
    with pytest.raises(ValueError, match="too large to compile"):
        big.compiled  # noqa: B018


def test_bad_shapes_are_errors():
    medium = CULTURES[1].compiled
    with pytest.raises(ValueError, match="last dimension 5"):
        medium.judge_batch(np.zeros((3, 4), bool), np.zeros((3, 1), bool), np.zeros(3))
    with pytest.raises(ValueError, match="last dimension 1"):
        medium.judge_batch(np.zeros((3, 5), bool), np.zeros((3, 2), bool), np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        medium.judge_batch(np.zeros((1, 5), bool), np.zeros((1, 1), bool), np.array([np.inf]))


def test_random_speeds_agree():
    hard = CULTURES[2]
    rng = np.random.default_rng(3)
    roads, vehicles = hard.draw_roads(rng, 2000), hard.draw_vehicles(rng, 2000)
    speeds = rng.uniform(0, 120, 2000)
    ok, expl = hard.compiled.judge_batch(roads, vehicles, speeds)
    for i in range(2000):
        road, vehicle = hard.road_dict(roads[i]), hard.vehicle_dict(vehicles[i])
        v = hard.verdict_from_mask(hard.holding(road, vehicle, speeds[i]))
        assert hard.judge(road, vehicle, speeds[i]) == v
        assert (ok[i], hard.compiled.explanations[expl[i]]) == (v.ok, v.explanation)


def test_table_speed_limits_equal_culture_speed_limits():
    for culture in CULTURES:
        compiled = culture.compiled
        combos = np.arange(compiled.ok.shape[0])
        lowest, highest = compiled.speed_limits(combos)
        for c in combos[:: max(1, len(combos) // 2000)]:
            road = culture.road_dict((c >> np.arange(compiled.n_road)) & 1)
            shifts = compiled.n_road + np.arange(compiled.n_vehicle)
            vehicle = culture.vehicle_dict((c >> shifts) & 1)
            expected = culture.speed_limits(road, vehicle)
            got = (None, None) if lowest[c] < 0 else (lowest[c], highest[c])
            assert got == expected
