"""Tests of alignest.stars."""
