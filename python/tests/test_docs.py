"""Every ```python block of the README and docs/python.md runs as it is written.

Each block runs in a fresh folder in which `robosync keygen --out fleet.key` has made the
pre-shared key the link examples open, with the CLI under test first on PATH; a block fails
the test when it raises.
"""

import os
import re
import subprocess

import pytest

from conftest import ROOT

DOCS = ["README.md", "docs/python.md"]


def python_blocks():
    for name in DOCS:
        text = (ROOT / name).read_text(encoding="utf-8")
        for m in re.finditer(r"^```python\n(.*?)^```", text, re.S | re.M):
            line = text[: m.start()].count("\n") + 1
            yield pytest.param(m.group(1), id=f"{name}:{line}")


@pytest.mark.parametrize("code", list(python_blocks()))
def test_python_block_runs(code, cli, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("PATH", f"{cli.path.parent}{os.pathsep}{os.environ.get('PATH', '')}")
    subprocess.run([str(cli.path), "keygen", "--out", "fleet.key"], check=True,
                   capture_output=True)
    exec(compile(code, "<docs>", "exec"), {"__name__": "__docs__"})


def test_the_docs_have_python_blocks():
    assert len(list(python_blocks())) >= 2
