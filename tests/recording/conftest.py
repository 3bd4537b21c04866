"""Recording-test fixtures; the helpers live in recording_support.py (a unique module name, so
the test folders don't shadow each other's ``conftest``)."""
from recording_support import graph_bags, shm_guard  # noqa: F401  (pytest fixtures)
