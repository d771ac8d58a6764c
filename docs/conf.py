"""Sphinx configuration of the lipm_mpc_ros manual (MyST markdown pages; `make docs` builds it into out/docs/).

The parameter, topic and service reference and the API reference are generated at every build from the
code (`_ext/ros_interface.py`): nothing there is written by hand, so it cannot drift from the nodes.
"""

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))
sys.path.insert(0, str(HERE.parent))  # the working tree first (also without an editable install)

project = "lipm_mpc_ros"
author = "lipm_mpc_ros maintainers"
copyright = "2026, lipm_mpc_ros maintainers"

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "ros_interface",
]
source_suffix = {".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "_ext", "Thumbs.db", ".DS_Store"]
myst_enable_extensions = ["dollarmath", "colon_fence", "deflist"]
myst_heading_anchors = 3

# API reference from the core's docstrings (Google style, read by napoleon).
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True}
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_ivar = True  # "Attributes:" as fields, not a second description of a dataclass field
# The core imports no ROS; the nodes' modules are documented as prose and generated tables, not autodoc.
nitpicky = False

html_theme = "alabaster"
html_title = "lipm_mpc_ros manual"
html_static_path = []
