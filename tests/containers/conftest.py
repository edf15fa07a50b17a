"""tests/containers/ is run by `make test-containers` (not by `make test`, which ignores it):
it needs a container engine and the images of `make image`. The numbers it measures are printed
at the end and written to runs/test-containers.json (docs/containers.md quotes them)."""
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def pytest_terminal_summary(terminalreporter):
    from test_compose_graph import REPORT
    if not REPORT:
        return
    terminalreporter.section("container measurements")
    terminalreporter.write_line(json.dumps(REPORT, indent=1, default=str))
    out = ROOT / "runs" / "test-containers.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(REPORT, indent=1, default=str) + "\n")
