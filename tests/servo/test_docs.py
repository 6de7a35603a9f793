"""The usage example of docs/servo.md runs."""

from __future__ import annotations

import re
from pathlib import Path

DOC = Path(__file__).resolve().parents[2] / "docs" / "servo.md"


def test_servo_doc_example_runs():
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(encoding="utf-8"), flags=re.S)
    assert blocks, "docs/servo.md has no python example"
    for code in blocks:
        exec(compile(code, str(DOC), "exec"), {"__name__": "servo_doc"})
