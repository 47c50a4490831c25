"""Instrument configurations: transforms assembled into measurement models, no new maths."""
