"""Scoring: metrics, the comparison engine, method plugins and the bounds every value is checked against."""
