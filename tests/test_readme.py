"""The README's two commands and .ci/run stay in step; examples run in quick mode."""

import importlib.util
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _commands():
    text = (ROOT / "README.md").read_text()
    return re.findall(r"^    (python3 -m venv .*)$", text, flags=re.M)


def test_readme_opens_with_the_two_commands():
    main_job, tests = _commands()[:2]
    assert main_job.endswith("geomech reproduce")
    assert tests.endswith("pytest")


def test_ci_runs_the_readme_test_command_as_written():
    ci = (ROOT / ".ci" / "run").read_text()
    assert _commands()[1] in ci.splitlines()


def _load_example(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "examples" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_example_sleigh_free_motion(capsys):
    result = _load_example("sleigh_free_motion").main(quick=True)
    assert result["energy_drift"] < 1e-9 and result["constraint_drift"] < 1e-12
    assert "max |E - E0|" in capsys.readouterr().out


def test_import_geomech_stays_light():
    code = "import sys, geomech; print(sorted(m for m in ('meshcat', 'matplotlib') if m in sys.modules))"
    import subprocess

    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_readme_code_blocks_run(monkeypatch):
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) >= 2
    monkeypatch.chdir(ROOT)  # the snippets load models/... relative to the checkout
    namespace = {}
    for block in blocks:
        exec(compile(block, "README.md", "exec"), namespace)
    assert namespace["result"].success and namespace["result"].residual < 1e-9
    assert namespace["robot"].k == 2 and namespace["run"].z.shape == (4001, 10)
