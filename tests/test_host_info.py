"""summary.json's host record (ctsac_jax/host_info.py): what it reads from /proc/cpuinfo, and a
key that moves with anything that can change the compiled arithmetic."""

from ctsac_jax import host_info

X86 = """processor	: 0
vendor_id	: AuthenticAMD
model name	: AMD EPYC 9B14
flags		: fpu sse sse2 sse4_2 avx avx2 fma avx512f avx512bw avx512vl avx512_bf16
processor	: 1
model name	: AMD EPYC 9B14
flags		: fpu sse sse2 sse4_2 avx avx2 fma avx512f avx512bw avx512vl avx512_bf16
"""
ARM = """processor	: 0
Features	: fp asimd evtstrm aes sve
CPU part	: 0xd40
"""


def test_cpu_model_and_isa_from_cpuinfo():
    assert host_info._cpu(X86) == ("AMD EPYC 9B14", ["sse4_2", "avx", "avx2", "fma", "avx512f",
                                                     "avx512bw", "avx512vl", "avx512_bf16"])
    _, isa = host_info._cpu(ARM)
    assert isa == ["asimd", "sve"]


def test_the_key_follows_the_isa_and_the_versions_not_itself():
    a = host_info.describe(X86)
    b = host_info.describe(X86.replace(" avx512f avx512bw avx512vl avx512_bf16", ""))
    assert a["cpu_isa"] != b["cpu_isa"] and a["key"] != b["key"]
    assert host_info.describe(X86) == a, "the same host, the same record"
    assert host_info.key(dict(a, jaxlib="0.0.0")) != a["key"]
    assert host_info.key(dict(a, cpu_count=a["cpu_count"] + 1)) != a["key"]
    assert host_info.key(dict(a, key="x")) == a["key"]
    for f in ("cpu", "cpu_isa", "jax", "jaxlib", "backend", "device", "xla_flags"):
        assert f in a, f
