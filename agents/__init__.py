"""Agents for stepstone-gym: the HZD controller (baseline) and learned policies."""
