"""Reproductions of published results (one module per paper).

Each module exposes ``reproduce(...) -> dict`` (the JSON object) and
``format_report(result) -> str``.
"""
