"""Test-wide settings: DDS stays on loopback, each test run has its own ROS domain."""
import os
import random

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
# A domain of our own for this pytest run (.ci/run sets it; a random one otherwise).
os.environ.setdefault("ROS_DOMAIN_ID", str(random.Random(os.getpid()).randint(1, 100)))
os.environ.setdefault("MPLBACKEND", "Agg")
