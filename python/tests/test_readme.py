"""The README's Python script runs as printed: against a coordinator and one Rust
worker, it submits ``examples/zdt1.toml``, watches it to the end and prints the front."""

from __future__ import annotations

import re
import subprocess
import sys

import flapfarm  # noqa: F401 (the script imports it: fail here first if it cannot)
from farm import REPO, Coordinator, rust_worker

README_URL = "http://127.0.0.1:50051"


def readme_script() -> str:
    text = (REPO / "README.md").read_text()
    section = text[text.index("### From Python"):]
    match = re.search(r"```python\n(.*?)```", section, re.S)
    assert match, "the README's From Python section has a python block"
    return match.group(1)


def test_the_readme_script_prints_the_front(coordinator: Coordinator) -> None:
    script = readme_script()
    assert README_URL in script and "examples/zdt1.toml" in script
    assert len(script.strip().splitlines()) <= 12, "the README promises a short script"
    with rust_worker(coordinator.url, "rust-readme", capacity=2):
        run = subprocess.run(
            [sys.executable, "-c", script.replace(README_URL, coordinator.url)],
            cwd=REPO, capture_output=True, text=True, timeout=600,
        )
    assert run.returncode == 0, run.stderr
    assert "generation 250/250" in run.stdout
    header = [line for line in run.stdout.splitlines() if line.split()[:4] == ["generation", "index", "f1", "f2"]]
    assert header, run.stdout[-2000:]
    assert "zdt1-smoke" in run.stdout, "the query's rows name the campaign"
