"""The README's two set-up commands stay true: CI runs exactly the test command it shows."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _commands():
    text = (ROOT / "README.md").read_text()
    block = text.split("```sh", 1)[1].split("```", 1)[0]
    return [line.strip() for line in block.strip().splitlines() if line.strip() and not line.startswith("#")]


def test_readme_has_the_main_job_and_the_test_command():
    main_job, tests = _commands()
    assert main_job.endswith("patrol run") or main_job.endswith("patrol solve")
    assert tests.endswith("python -m pytest")


def test_ci_runs_the_readme_test_command():
    _, tests = _commands()
    assert tests in (ROOT / ".ci" / "run").read_text()


def test_pytest_exit_code_5_cannot_pass():
    # pytest exits 5 when it collects nothing; `set -e` in .ci/run turns that into a red CI, as long
    # as nothing after the test command can swallow its status (no `|| true`, no `; exit 0`).
    script = (ROOT / ".ci" / "run").read_text()
    _, tests = _commands()
    assert "set -euo pipefail" in script
    after = script.split(tests, 1)[1]
    assert "||" not in after and "exit 0" not in after


def test_ci_lints_and_type_checks():
    script = (ROOT / ".ci" / "run").read_text()
    assert "ruff check patrol tests" in script and "mypy" in script
