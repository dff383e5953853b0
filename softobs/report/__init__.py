"""Figures and HTML reports of a results folder."""
