"""The README's Python quick-start runs as written, and `import jaxgrasp` stays light."""

import os
import re
import subprocess
import sys

README = os.path.join(os.path.dirname(__file__), "..", "README.md")


def test_readme_quickstart_runs():
    with open(README) as f:
        text = f.read()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, "README has no python block"
    for code in blocks:
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             timeout=600)
        assert out.returncode == 0, out.stderr[-3000:]


def test_import_is_light():
    code = ("import sys, jaxgrasp; heavy = [m for m in ('mujoco', 'trimesh', 'scipy', "
            "'clarabel', 'mujoco.mjx') if m in sys.modules]; print(heavy); "
            "assert not heavy, heavy")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
