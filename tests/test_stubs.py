"""The .pyi stub of the native module matches the module (mypy.stubtest)."""

import subprocess
import sys


def test_native_stub_matches_the_module():
    result = subprocess.run(
        [sys.executable, "-m", "mypy.stubtest", "safe_env._rdcbf", "--concise"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 0, result.stdout + result.stderr
