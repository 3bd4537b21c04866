"""Graph-test fixtures; the helpers live in graph_support.py (a unique module name, so the
test folders don't shadow each other's ``conftest``)."""
from graph_support import params_file, ros_env  # noqa: F401  (pytest fixtures)
