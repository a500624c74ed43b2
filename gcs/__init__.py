"""Swarm GCS: a central, leaderless formation-control ground station for UAV swarms."""

__version__ = "0.1.0"
