"""Shared helpers of the benchmark scripts: machine/version header, Markdown tables."""

from __future__ import annotations


def machine_header() -> str:
    from endomotion.utils.machine import machine_line

    return "machine: " + machine_line()


def md_table(header: list[str], rows: list[list]) -> str:
    def fmt(v):
        return f"{v:.3g}" if isinstance(v, float) else str(v)
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(v) for v in r) + " |" for r in rows]
    return "\n".join(lines)
