"""Provenance: every run's status.json says what made it (code, libraries, CPU, threads), one
entry per stretch of training that ran differently."""

import json

import pytest
import torch

from xaer.training import provenance as prov
from xaer.training import runs
from xaer.training.train import resume, train

from .test_train import cartpole as train_cartpole


def cartpole(**fields):
    """test_train's CartPole run, 600 steps, a checkpoint every 200."""
    return train_cartpole(**{"total_steps": 600, "checkpoint_interval": 200, **fields})


def test_fields_of_this_process():
    entry = prov.provenance("fp32", "cpu")
    assert {"xaer", "git_commit", "git_dirty", "python", "torch", "numpy", "numba", "cpu",
            "cpu_flags", "cpu_capability", "torch_threads", "precision",
            "device"} <= set(entry)
    assert entry["torch"] == torch.__version__
    assert entry["cpu"] and set(entry["cpu_flags"]) <= set(prov.VECTOR_FLAGS)
    assert entry["torch_threads"] == torch.get_num_threads()
    assert entry["git_commit"] is None or len(entry["git_commit"]) == 40
    assert json.loads(json.dumps(entry)) == entry  # plain data


def test_differs_ignores_the_starting_step():
    a = {"from_step": 0, "cpu": "A", "torch": "1"}
    assert prov.differs(a, {**a, "from_step": 100}) == []
    assert prov.differs(a, {**a, "cpu": "B", "numpy": "2"}) == ["cpu", "numpy"]


def test_status_records_the_run_and_every_resume(tmp_path, monkeypatch):
    run_dir = train(cartpole(), tmp_path / "run", stop_at=200)
    first = runs.read_status(run_dir).provenance
    assert len(first) == 1 and first[0]["from_step"] == 0
    assert first[0]["torch_threads"] == 1 and first[0]["precision"] == "fp32"
    resume(run_dir, stop_at=400)  # the same machine and code: an entry that changes nothing
    again = runs.read_status(run_dir).provenance
    assert again[0] == first[0] and again[1]["from_step"] == 200
    assert again[1]["changed"] == [] and prov.differs(again[0], again[1]) == []
    machine = dict(prov._machine())
    monkeypatch.setattr(prov, "_machine", lambda: {**machine, "cpu": "Another CPU"})
    resume(run_dir)
    status = runs.read_status(run_dir)
    assert status.complete
    assert [e["cpu"] for e in status.provenance] == [machine["cpu"]] * 2 + ["Another CPU"]
    assert status.provenance[2]["from_step"] == 400
    assert status.provenance[2]["changed"] == ["cpu"]


def cpuinfo(model, flags, processors=2):
    """A /proc/cpuinfo text of ``processors`` alike x86 processors."""
    block = (f"processor\t: {{}}\nvendor_id\t: x\nmodel name\t: {model}\n"
             f"flags\t\t: fpu sse sse2 {flags}\nbogomips\t: 4800.00\n\n")
    return "".join(block.format(i) for i in range(processors))


AARCH64 = ("processor\t: 0\nBogoMIPS\t: 243.75\nFeatures\t: fp asimd evtstrm aes pmull sha1 "
           "sha2 crc32 atomics fphp asimdhp cpuid asimdrdm lrcpc dcpop asimddp bf16\n"
           "CPU implementer\t: 0x41\nCPU part\t: 0xd0c\n\n")

CPUS = {  # name: (/proc/cpuinfo, model, ISA levels, native bf16, recorded flags)
    "AVX2-only AMD": (cpuinfo("AMD EPYC 7B13", "avx avx2 fma bmi2"), "AMD EPYC 7B13", ("AVX2",),
                      False, ["avx2"]),
    "Zen 4": (cpuinfo("AMD EPYC 9R14 96-Core Processor",
                      "avx2 avx512f avx512dq avx512_bf16 avx512vnni"),
              "AMD EPYC 9R14 96-Core Processor", ("AVX2", "AVX-512", "AVX512_BF16"), True,
              ["avx2", "avx512f", "avx512_bf16"]),
    "Sapphire Rapids": (cpuinfo("Intel(R) Xeon(R) Platinum 8488C",
                                "avx2 avx512f avx512_bf16 avx512_fp16 amx_bf16 amx_tile amx_int8"),
                        "Intel(R) Xeon(R) Platinum 8488C",
                        ("AVX2", "AVX-512", "AVX512_BF16", "AMX"), True,
                        ["avx2", "avx512f", "avx512_bf16", "avx512_fp16", "amx_tile",
                         "amx_bf16"]),
    "aarch64, no flags": (AARCH64, "aarch64", (), False, []),
}


@pytest.fixture
def fake_cpu(monkeypatch):
    """Make this process read a given /proc/cpuinfo text (the caches cleared around it)."""
    def use(text):
        monkeypatch.setattr(prov, "_cpuinfo_text", lambda: text)
        prov._cpuinfo.cache_clear()
        prov._machine.cache_clear()

    monkeypatch.setattr(prov.platform, "machine", lambda: "aarch64")
    yield use
    prov._cpuinfo.cache_clear()
    prov._machine.cache_clear()


@pytest.mark.parametrize("name", list(CPUS))
def test_isa_levels_and_native_bf16_from_cpuinfo(fake_cpu, name):
    text, model, isa, bf16, flags = CPUS[name]
    parsed_model, parsed_flags = prov._parse_cpuinfo(text)
    assert parsed_model == model and set(flags) <= parsed_flags
    fake_cpu(text)
    assert prov.cpu_model() == model
    assert prov.cpu_isa() == isa
    assert prov.native_bf16() is bf16
    entry = prov.provenance("fp32", "cpu")
    assert entry["cpu"] == model and entry["cpu_flags"] == flags


def test_amx_without_bf16_is_not_native_bf16(fake_cpu):
    fake_cpu(cpuinfo("An AMX-INT8 part", "avx2 avx512f amx_tile amx_int8"))
    assert prov.cpu_isa() == ("AVX2", "AVX-512", "AMX") and not prov.native_bf16()


def test_cpuinfo_read_once_and_without_proc(fake_cpu, monkeypatch):
    """Without /proc/cpuinfo: platform's word for the model, no flags; read once a process."""
    reads = []

    def no_proc():
        reads.append(1)

    fake_cpu(None)
    monkeypatch.setattr(prov, "_cpuinfo_text", no_proc)
    monkeypatch.setattr(prov.platform, "processor", lambda: "arm")
    assert prov.cpu_model() == "arm" and prov.cpu_isa() == () and not prov.native_bf16()
    assert len(reads) == 1


def test_this_machine():
    isa = prov.cpu_isa()
    assert set(isa) <= {name for name, _ in prov.ISA_LEVELS}
    assert not prov.native_bf16() or {"AVX512_BF16", "AMX"} & set(isa)
