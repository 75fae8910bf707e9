"""xaer bench train: the FLOP count of each learner's step, a smoke run with tiny budgets (no
timing asserted), its table and JSON, the CPU it names and the warning for emulated bf16."""

import json

import numpy as np
import pytest
import torch
from gymnasium import spaces

from xaer.agents import make_agent
from xaer.bench import train as bench_train
from xaer.bench.roofline import Product, backward, forward, gflop_per_step, step_products
from xaer.bench.train import BF16_EMULATED, Measurement, cases_of, report
from xaer.commands import bench_train as bench_command
from xaer.commands.bench_train import main
from xaer.training import provenance

BOX = spaces.Box(-1, 1, (10,), np.float32)


def test_products_of_linear_layers():
    layers = [(10, 8), (8, 4)]
    assert forward(layers, 32) == [Product(32, 10, 8), Product(32, 8, 4)]
    # weight gradients (out × rows @ rows × in), then input gradients past the first layer
    assert backward(layers, 32) == [Product(8, 32, 10), Product(4, 32, 8), Product(32, 4, 8)]
    assert backward(layers, 32, weights=False, first_input=True) == [
        Product(32, 8, 10), Product(32, 4, 8)]
    assert Product(2, 3, 4, 0.5).flop == 24.0


def test_dqn_step_flops_counted_from_its_layers():
    agent = make_agent("dqn", BOX, spaces.Discrete(3), hidden_sizes=(8,), num_atoms=5,
                       batch_size=4)
    # torso 10→8, advantage 8→15, value 8→5; double Q: online over 8 rows, target over 4
    macs = 10 * 8 + 8 * 15 + 8 * 5
    expected = 2 * (8 * macs + 4 * macs + 4 * macs + 4 * (macs - 10 * 8))
    assert gflop_per_step(step_products(agent)) * 1e9 == pytest.approx(expected)
    single = make_agent("dqn", BOX, spaces.Discrete(3), hidden_sizes=(8,), num_atoms=5,
                        batch_size=4, double_q=False)
    assert gflop_per_step(step_products(single)) * 1e9 == pytest.approx(expected - 2 * 4 * macs)


def test_td3_actor_products_are_shared_by_the_policy_delay():
    kw = {"hidden_sizes": (8,), "batch_size": 4}
    every, delayed = (make_agent("td3", BOX, spaces.Box(-1, 1, (2,)), policy_delay=d, **kw)
                      for d in (1, 2))
    flops = [gflop_per_step(step_products(a)) for a in (every, delayed)]
    sac = gflop_per_step(step_products(make_agent("sac", BOX, spaces.Box(-1, 1, (2,)), **kw)))
    assert flops[0] > flops[1] > 0 and sac > 0


def test_report_and_projection():
    ms = [Measurement("XADQN HOW+WHY, modern", "dqn", "modern", "xaer/GridDrive-Medium-v0", 1,
                      4000.0, 62.5, 70.0, 1.0, 70.0, 140.0, 0.5, 2.0, precision="bf16"),
          Measurement("SB3 DQN", "dqn", None, "xaer/GridDrive-Medium-v0", 1, 2000.0, 31.25,
                      vs_sb3=1.0)]
    lines = report(ms).splitlines()
    assert lines[0].startswith("| task | implementation | threads | precision | env steps/s |")
    assert lines[0].endswith("| × SB3 | projected wall time of a 4·10⁷-step run |")
    assert lines[2] == ("| GridDrive-Medium-v0 | XADQN HOW+WHY, modern | 1 | bf16 | 4,000 | 62.5 "
                        "| 70.0 | 1.000 | 70.0 | 140.0 | 50% | 2.00× | 2.8 h |")
    assert lines[3] == ("| GridDrive-Medium-v0 | SB3 DQN | 1 | fp32 | 2,000 | 31.2 | - | - | - | "
                        "- | - | 1.00× | 5.6 h |")
    assert ms[0].as_dict()["hours_per_4e7"] == pytest.approx(40_000_000 / 4000 / 3600)
    assert ms[0].as_dict()["precision"] == "bf16" and ms[1].as_dict()["precision"] == "fp32"


def test_cases():
    names = [c.name for c in cases_of(["dqn", "sac"], ["modern", "paper"],
                                      ["bf16", "expected"])]
    assert names == ["XADQN HOW+WHY, modern", "XADQN HOW+WHY, modern, bf16",
                     "XADQN HOW+WHY, modern, expected-value head",
                     "XADQN HOW+WHY, paper", "XADQN HOW+WHY, paper, bf16",
                     "XADQN HOW+WHY, paper, expected-value head",
                     "XASAC HOW+WHY, modern", "XASAC HOW+WHY, modern, bf16",
                     "XASAC HOW+WHY, paper", "XASAC HOW+WHY, paper, bf16"]
    config = cases_of(["dqn"], ["paper"], [])[0].config(1000, 256, None, 1)
    assert config.num_envs == 1 and config.agent["activation"] == "tanh"


def test_smoke(capsys):
    pytest.importorskip("stable_baselines3")
    argv = ["--algos", "dqn,td3", "--preset", "modern", "--xaer-steps", "256",
            "--sb3-steps", "128", "--learning-starts", "256", "--threads", "1", "--json"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["cpu"] == bench_train.cpu_record(1)
    rows = out["cases"]
    assert [r["name"] for r in rows] == ["XADQN HOW+WHY, modern", "XATD3 HOW+WHY, modern",
                                         "SB3 DQN", "SB3 TD3"]
    for row in rows[:2]:
        assert row["gflop_per_grad_step"] > 0 and row["efficiency"] > 0
        assert row["efficiency"] == pytest.approx(row["learner_gflops"] / row["matmul_gflops"])
        assert row["vs_sb3"] > 0 and row["hours_per_4e7"] > 0
    assert [r["precision"] for r in rows] == ["fp32"] * 4
    assert main(["--algos", "sac", "--preset", "paper", "--xaer-steps", "128",
                 "--learning-starts", "256", "--threads", "1", "--no-sb3"]) == 0
    captured = capsys.readouterr()
    assert captured.out.startswith(bench_train.cpu_line(bench_train.cpu_record(1)) + "\n\n|")
    assert "| GraphDrive-Medium-v0 | XASAC HOW+WHY, paper | 1 | fp32 |" in captured.out
    assert BF16_EMULATED not in captured.err  # no bf16 case


def test_profile(capsys):
    """--profile: the matrix products' share of the learner's op time and the top operators,
    shares in (0, 1], sorted, in the JSON and under the table."""
    argv = ["--algos", "sac", "--preset", "modern", "--xaer-steps", "128",
            "--learning-starts", "256", "--threads", "1", "--no-sb3", "--profile"]
    assert main([*argv, "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)["cases"]
    profile = row["profile"]
    shares = [share for _, share in profile["top_ops"]]
    assert 0 < profile["matmul_share"] < 1 and profile["matmul_gflops_in_step"] > 0
    assert shares == sorted(shares, reverse=True) and 0 < sum(shares) <= 1 + 1e-9
    assert {"aten::addmm", "aten::baddbmm"} & {name for name, _ in profile["top_ops"]}
    assert main(argv) == 0
    assert "XASAC HOW+WHY, modern: matrix products " in capsys.readouterr().out


def test_cpu_record_and_line():
    cpu = bench_train.cpu_record(3)
    assert cpu == {"model": provenance.cpu_model(), "isa": list(provenance.cpu_isa()),
                   "native_bf16": provenance.native_bf16(),
                   "torch_capability": torch.backends.cpu.get_cpu_capability(),
                   "torch_threads": 3}
    assert bench_train.cpu_record(None)["torch_threads"] == torch.get_num_threads()
    line = bench_train.cpu_line({"model": "AMD EPYC", "isa": ["AVX2"], "native_bf16": False,
                                 "torch_capability": "AVX2", "torch_threads": 1})
    assert line == ("CPU: AMD EPYC; ISA: AVX2; bf16: emulated (no AVX512_BF16 or AMX); "
                    "torch kernels: AVX2; torch threads: 1")
    line = bench_train.cpu_line({"model": "Xeon", "isa": ["AVX2", "AVX-512", "AVX512_BF16",
                                 "AMX"], "native_bf16": True, "torch_capability": "AVX512",
                                 "torch_threads": 2})
    assert "ISA: AVX2, AVX-512, AVX512_BF16, AMX; bf16: native;" in line
    assert "ISA: none known;" in bench_train.cpu_line({**cpu, "isa": []})


def test_case_precision(monkeypatch):
    """Each case runs and reports in its agent's precision (the run itself faked here)."""
    fp32, bf16 = cases_of(["sac"], ["modern"], ["bf16"])
    assert (bf16.precision, fp32.precision) == ("bf16", "fp32")
    monkeypatch.setattr(bench_train, "time_loop", lambda config: (640, 1.0))
    seen = []

    def learner(config, profile=False):
        seen.append(config.agent["precision"])
        return 10.0, 1.0, 10.0, 20.0, None

    monkeypatch.setattr(bench_train, "learner_figures", learner)
    ms = [bench_train.measure_case(c, 256, 256, None, 1) for c in (fp32, bf16)]
    assert [m.precision for m in ms] == seen == ["fp32", "bf16"]
    assert ms[1].env_steps_per_s == 640 and ms[1].efficiency == 0.5


@pytest.mark.parametrize("native", [False, True])
@pytest.mark.parametrize("extra", ["bf16", ""])
def test_emulated_bf16_warns_but_runs(monkeypatch, capsys, native, extra):
    """A bf16 case on a CPU without native bf16: one warning line on stderr, then the run as
    asked; none on a bf16-capable CPU or without a bf16 case (the measurements faked)."""
    monkeypatch.setattr(provenance, "native_bf16", lambda: native)
    asked = []

    def run(algos, presets, *args, **kwargs):
        asked.append(args[6])  # the extras
        return [Measurement("XADQN HOW+WHY, modern, bf16", "dqn", "modern",
                            "xaer/GridDrive-Medium-v0", 1, 4000.0, 62.5, precision="bf16")]

    monkeypatch.setattr(bench_command, "run", run)  # the name the command calls
    assert main(["--algos", "dqn", "--preset", "modern", "--extra", extra, "--no-sb3",
                 "--threads", "1", "--json"]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert out["cpu"]["native_bf16"] is native and out["cases"][0]["precision"] == "bf16"
    assert asked == [[extra] if extra else []]
    warned = not native and extra == "bf16"
    assert captured.err == (BF16_EMULATED + "\n" if warned else "")
    assert "\n" not in BF16_EMULATED


@pytest.mark.parametrize("argv", [["--algos", "ppo"], ["--preset", "old"], ["--extra", "fp8"],
                                  ["--threads", "0"], ["--repeats", "0"]])
def test_bad_arguments(argv):
    with pytest.raises(SystemExit):
        main(argv)
