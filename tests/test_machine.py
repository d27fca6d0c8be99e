"""The machine line of benchmark records: the CPU's model name and the flags that decide its fast precision."""
from coghp_core import machine


def _cpuinfo(tmp_path, model: str, flags: str):
    path = tmp_path / "cpuinfo"
    path.write_text(f"processor\t: 0\nmodel name\t: {model}\nflags\t\t: {flags}\n\n"
                    f"processor\t: 1\nmodel name\t: {model}\nflags\t\t: {flags}\n")
    return str(path)


def test_summary_names_the_precision_flags_a_vendor_only_model_name_hides(tmp_path, monkeypatch):
    monkeypatch.setattr(machine, "CPUINFO", _cpuinfo(tmp_path, "AMD EPYC", "fpu sse2 avx2 avx512f avx512bw "
                                                                           "avx512_bf16 avx512_vnni"))
    assert machine.cpu_model() == "AMD EPYC"
    assert machine.cpu_summary() == "AMD EPYC (avx512f, avx512_bf16)"


def test_summary_of_an_amx_cpu_and_of_one_without_avx512(tmp_path, monkeypatch):
    monkeypatch.setattr(machine, "CPUINFO", _cpuinfo(tmp_path, "Intel(R) Xeon(R) Platinum 8488C",
                                                     "avx2 avx512f avx512_bf16 amx_bf16 amx_tile amx_int8"))
    assert machine.cpu_summary() == "Intel(R) Xeon(R) Platinum 8488C (avx512f, avx512_bf16, amx_tile)"
    monkeypatch.setattr(machine, "CPUINFO", _cpuinfo(tmp_path, "AMD EPYC 7B13", "fpu avx avx2 fma"))
    assert machine.cpu_summary() == "AMD EPYC 7B13 (no AVX-512)"


def test_without_cpuinfo_the_model_falls_back_to_the_platform(tmp_path, monkeypatch):
    monkeypatch.setattr(machine, "CPUINFO", str(tmp_path / "missing"))
    assert machine.cpu_model()  # platform.processor() or platform.machine(), never empty
    assert machine.cpu_summary().endswith("(no AVX-512)")
