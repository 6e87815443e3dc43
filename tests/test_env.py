"""rastray.harness.env: the libLLVM choice that keeps Dr.Jit from aborting the process."""
import json
import os
import subprocess
import sys

from rastray.harness import env


def test_llvm_version_parsing():
    assert env.llvm_version_of("/usr/lib/x86_64-linux-gnu/libLLVM-19.so") == 19
    assert env.llvm_version_of("/usr/lib/x86_64-linux-gnu/libLLVM-15.so.1") == 15
    assert env.llvm_version_of("/usr/lib/llvm-17/lib/libLLVM.so") == 17
    assert env.llvm_version_of("/opt/libLLVM.so.18.1") == 18
    assert env.llvm_version_of("/usr/lib/libfoo.so") is None


def _prepare_in_subprocess(extra_env):
    code = ("import json, dataclasses, warnings; warnings.simplefilter('ignore');"
            "from harness import env; i = env.prepare(quiet=True);"
            "print(json.dumps(dataclasses.asdict(i)))")
    e = {k: v for k, v in os.environ.items()
         if k not in ("RASTRAY_ENV_DONE", "RASTRAY_MITSUBA_VARIANT", "DRJIT_LIBLLVM_PATH")}
    e.update(extra_env)
    r = subprocess.run([sys.executable, "-c", code], env=e, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_old_llvm_only_falls_back_to_scalar(tmp_path):
    # a machine whose only libLLVM is version 15: the LLVM variant must not be chosen
    fake = tmp_path / "libLLVM-15.so"
    fake.write_bytes(b"not a library")
    info = _prepare_in_subprocess({"DRJIT_LIBLLVM_PATH": str(fake), "RASTRAY_LLVM_GLOB": str(tmp_path / "*.so")})
    assert info["variant"] == "scalar_rgb"
    assert "LLVM 15" in info["reason"] and "libllvm19" in info["reason"]


def test_broken_new_llvm_is_probed_not_trusted(tmp_path):
    # a file that claims to be LLVM 19 but is not a library: the subprocess probe fails, we fall back
    fake = tmp_path / "libLLVM-19.so"
    fake.write_bytes(b"garbage")
    info = _prepare_in_subprocess({"RASTRAY_LLVM_GLOB": str(tmp_path / "*.so"),
                                   "RASTRAY_CACHE": str(tmp_path / "cache")})
    assert info["variant"] == "scalar_rgb"
    assert "probe failed" in info["reason"]


def test_this_machine_uses_llvm_when_libllvm19_is_installed():
    found = [v for v, _ in env.find_libllvm() if v >= env.MIN_LLVM]
    info = env.prepare(quiet=True)
    if found:
        assert info.variant == "llvm_ad_rgb", info.reason
    else:
        assert info.variant == "scalar_rgb" and "libllvm19" in info.reason
