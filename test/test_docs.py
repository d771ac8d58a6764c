"""The manual (``make docs``): it builds without a warning, and it documents everything the nodes declare.

The manual's parameter, topic and service reference is generated from the nodes at each build
(``docs/_ext/ros_interface.py``). These tests read what the nodes declare on their own (each node class of
``lipm_mpc_ros.ros`` instantiated in a child interpreter with discovery off: its parameters with their
descriptors, defaults and units, its publishers and subscriptions; every topic name literal of the node
modules' sources) and check the built HTML against it: a parameter or topic a node declares that the manual
lacks, or shows with another unit, range or default, fails here. Every topic must also be explained on a
written page (not only listed), every core module be in the API reference, and every figure of the manual
and the README come with the command that reproduces it.
"""

from __future__ import annotations

import ast
import json
import math
import os
import re
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"
NODE_MODULES_DIR = REPO / "lipm_mpc_ros" / "ros"

pytestmark = pytest.mark.slow

# Run in a child interpreter (rclpy initialized there, discovery off): what every node declares, raw.
DECLARATIONS = r'''
import ast, importlib, inspect, json, os, sys
from pathlib import Path
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "OFF"
import rclpy
from rclpy.node import Node
from lipm_mpc_ros.ros.runtime import declare_process_parameters

repo = Path(sys.argv[1])
modules = {f"lipm_mpc_ros.ros.{p.stem}" for p in (repo / "lipm_mpc_ros" / "ros").glob("*_node.py")}
setup = ast.parse((repo / "setup.py").read_text())
for node in ast.walk(setup):  # every console script of lipm_mpc_ros.ros
    if isinstance(node, ast.Constant) and isinstance(node.value, str) and "= lipm_mpc_ros.ros." in node.value:
        modules.add(node.value.split("=")[1].split(":")[0].strip())
rclpy.init(args=["--ros-args", "--log-level", "FATAL"])
out = []
for name in sorted(modules):
    module = importlib.import_module(name)
    for _, cls in inspect.getmembers(module, inspect.isclass):
        if not (issubclass(cls, Node) and cls.__module__ == name and isinstance(getattr(cls, "NAME", None), str)):
            continue
        node = cls()
        declare_process_parameters(node)  # what runtime.run adds to every node it runs
        names = sorted(node._parameters)
        parameters = []
        for pname, d in zip(names, node.describe_parameters(names)):
            value = node.get_parameter(pname).value
            parameters.append({
                "name": pname, "value": value if not hasattr(value, "tolist") else value.tolist(),
                "type": d.type, "description": d.description,
                "float_range": [[r.from_value, r.to_value] for r in d.floating_point_range],
                "int_range": [[r.from_value, r.to_value] for r in d.integer_range],
                "constraints": d.additional_constraints})
        topics = sorted({("pub", p.topic_name) for p in node.publishers} | {("sub", s.topic_name) for s in node.subscriptions})
        out.append({"node": cls.NAME, "module": name, "source": inspect.getsourcefile(module),
                    "parameters": parameters, "topics": topics})
        node.destroy_node()
rclpy.shutdown()
print(json.dumps(out))
'''
RCLPY_TOPICS = {"/parameter_events", "/rosout"}
TOPIC_CALLS = {"create_publisher", "create_subscription", "guarded_subscription", "_publisher", "publisher"}


def _child_env(tmp: Path) -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE="OFF", ROS_LOG_DIR=str(tmp / "ros_log"), PYTHONDONTWRITEBYTECODE="1")
    return env


@pytest.fixture(scope="module")
def declared(tmp_path_factory) -> list[dict]:
    tmp = tmp_path_factory.mktemp("declared")
    run = subprocess.run([sys.executable, "-c", DECLARATIONS, str(REPO)], capture_output=True, text=True,
                         env=_child_env(tmp), cwd=REPO, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    nodes = json.loads(run.stdout.strip().splitlines()[-1])
    assert {n["node"] for n in nodes} >= {"lipm_mpc", "fake_robot"}
    return nodes


@pytest.fixture(scope="module")
def manual(tmp_path_factory) -> Path:
    """The manual built as ``make docs`` builds it (warnings are errors), into a temporary directory."""
    tmp = tmp_path_factory.mktemp("manual")
    run = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", "-d", str(tmp / "doctrees"),
         str(DOCS), str(tmp / "html")], capture_output=True, text=True, env=_child_env(tmp), cwd=REPO, timeout=1200)
    assert run.returncode == 0, f"sphinx -W failed:\n{run.stdout[-3000:]}\n{run.stderr[-5000:]}"
    assert "WARNING" not in run.stderr, run.stderr[-5000:]
    return tmp / "html"


class _Tables(HTMLParser):
    """The tables of an HTML page that have an id: id -> rows of cell texts (header row included)."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: dict[str, list[list[str]]] = {}
        self._table: list[list[str]] | None = None
        self._cell: list[str] | None = None

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "table" and attrs.get("id"):
            self._table = self.tables.setdefault(attrs["id"], [])
        elif tag == "tr" and self._table is not None:
            self._table.append([])
        elif tag in ("td", "th") and self._table is not None:
            self._cell = []

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None and self._table is not None:
            self._table[-1].append(" ".join("".join(self._cell).split()))
            self._cell = None
        elif tag == "table":
            self._table = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def tables(page: Path) -> dict[str, list[dict[str, str]]]:
    parser = _Tables()
    parser.feed(page.read_text())
    return {key: [dict(zip(rows[0], row)) for row in rows[1:]] for key, rows in parser.tables.items() if rows}


def _matches_default(cell: str, value) -> bool:
    if isinstance(value, bool):
        return cell == ("true" if value else "false")
    if isinstance(value, (int, float)):
        return float(cell) == pytest.approx(float(value), rel=1e-12, abs=0.0)
    if isinstance(value, str):
        return cell == f'"{value}"'
    return bool(cell)


def declared_unit(description: str) -> str:
    """The unit a descriptor's description ends with (``... [m/s]``, before ``(one of: ...)``), else ``—``."""
    match = re.search(r" \[([^\[\]]+)\](?: \(one of: [^()]*\))?$", description)
    return match.group(1) if match else "—"


def test_declared_unit_is_read_from_the_descriptor() -> None:
    assert declared_unit("Sole width [m]") == "m"
    assert declared_unit("Gravity g [m/s^2]") == "m/s^2"
    assert declared_unit("Controller (one of: proxqp, riccati)") == "—"
    assert declared_unit("Configure and activate at start (false: wait)") == "—"


def test_the_manual_builds_without_a_warning(manual: Path) -> None:
    pages = {p.stem for p in DOCS.glob("*.md")}
    built = {p.stem for p in manual.glob("*.html")}
    assert pages <= built, f"pages not built: {sorted(pages - built)}"


def test_every_declared_parameter_is_in_the_manual_with_unit_range_and_default(manual, declared) -> None:
    reference = tables(manual / "reference.html")
    missing = []
    for node in declared:
        rows = {row["name"]: row for row in reference.get(f"parameters-{node['node'].replace('_', '-')}", [])}
        assert rows, f"no parameter table for node {node['node']} in reference.html"
        for p in node["parameters"]:
            row = rows.get(p["name"])
            where = f"{node['node']}.{p['name']}"
            if row is None:
                missing.append(f"{where}: not in the manual")
                continue
            if not _matches_default(row["default"], p["value"]):
                missing.append(f"{where}: default {row['default']!r} in the manual, {p['value']!r} declared")
            unit = declared_unit(p["description"])
            if row["unit"] != unit:
                missing.append(f"{where}: unit {row['unit']!r} in the manual, {unit!r} declared")
            if p["float_range"] or p["int_range"]:
                low, high = (p["float_range"] or p["int_range"])[0]
                bounds = row["range"].strip("[]").split(", ")
                if len(bounds) != 2 or [_parse(b) for b in bounds] != [float(low), float(high)]:
                    missing.append(f"{where}: range {row['range']!r} in the manual, [{low}, {high}] declared")
            elif p["constraints"] and row["range"] != p["constraints"]:
                missing.append(f"{where}: range {row['range']!r} in the manual, {p['constraints']!r} declared")
            elif not row["range"]:
                missing.append(f"{where}: no range in the manual")
            if not row["description"]:
                missing.append(f"{where}: declared without a description")
    assert not missing, "\n".join(missing)


def _parse(text: str) -> float:
    text = text.strip()
    if text in ("∞", "-∞"):
        return math.inf if text == "∞" else -math.inf
    return float(text)


def _topic_literals(source: Path) -> set[str]:
    """Topic names written in a node module's create_publisher/create_subscription-like calls."""
    found = set()
    for call in ast.walk(ast.parse(source.read_text())):
        if not isinstance(call, ast.Call) or len(call.args) < 2:
            continue
        name = call.func.attr if isinstance(call.func, ast.Attribute) else getattr(call.func, "id", "")
        topic = call.args[1]
        if name in TOPIC_CALLS and isinstance(topic, ast.Constant) and isinstance(topic.value, str):
            found.add(topic.value if topic.value.startswith("/") else "/" + topic.value)
    return found


def test_every_topic_is_in_the_reference(manual, declared) -> None:
    rows = tables(manual / "reference.html")["ros-topics-table"]
    documented = {(row["node"], row["dir"], row["topic"]) for row in rows}
    missing = [f"{node['node']} {direction} {topic}" for node in declared for direction, topic in node["topics"]
               if topic not in RCLPY_TOPICS and (node["node"], direction, topic) not in documented]
    # A topic a node creates only under some setting is still written in its source: it must be listed too.
    for node in declared:
        for topic in _topic_literals(Path(node["source"])):
            if not any(row["node"] == node["node"] and row["topic"] == topic for row in rows):
                missing.append(f"{node['node']} {topic} (in {Path(node['source']).name})")
    assert not missing, "topics missing from the reference: " + ", ".join(missing)


def test_every_topic_is_explained_on_a_written_page(declared) -> None:
    written = "\n".join(p.read_text() for p in DOCS.glob("*.md") if p.stem != "reference")
    spans = set(re.findall(r"`([^`\n]+)`", written))
    names = {topic for node in declared for _, topic in node["topics"] if topic not in RCLPY_TOPICS}
    unexplained = sorted(t for t in names
                         if not any(re.search(rf"(^|[/\s]){re.escape(t.lstrip('/'))}($|[\s.,:)])", s) for s in spans))
    assert not unexplained, f"topics no written page of docs/ mentions (in backticks): {unexplained}"


def test_every_core_module_is_in_the_api_reference(manual) -> None:
    api = (manual / "api.html").read_text()
    modules = sorted(p.stem for p in (REPO / "lipm_mpc_ros").glob("*.py") if p.stem != "__init__")
    missing = [m for m in modules if f'id="module-lipm_mpc_ros.{m}"' not in api]
    assert not missing, f"core modules missing from the API reference: {missing}"


COMMAND = re.compile(r"(simulate|bench|python|make |\.venv/bin/|pytest)")
FIGURE = re.compile(r"!\[[^\]]*\]\(([^)]+)\)|^```\{(?:figure|image)\}\s*(\S+)|^:::\{(?:figure|image)\}\s*(\S+)", re.M)


def figures_without_command(text: str) -> list[str]:
    """Figures (Markdown images, MyST figure/image directives) with no command within 8 lines around them:
    an inline code span, or a line of a fenced code block, naming simulate, bench, python, make or pytest."""
    lines = text.splitlines()
    in_code, fence = [], False
    for line in lines:
        if line.startswith("```") and not (FIGURE.match(line) and not fence):
            fence = not fence
            in_code.append(False)
        else:
            in_code.append(fence)
    bad = []
    for i, line in enumerate(lines):
        for match in FIGURE.finditer(line):
            window = range(max(0, i - 3), min(len(lines), i + 9))
            commands = [lines[k] for k in window if in_code[k]]
            commands += [span for k in window if not in_code[k] and not lines[k].startswith("```")
                         for span in re.findall(r"`([^`]+)`", lines[k])]
            if not any(COMMAND.search(c) for c in commands):
                bad.append(next(g for g in match.groups() if g))
    return bad


def test_the_figure_check_finds_a_figure_without_its_command() -> None:
    assert figures_without_command("# t\n\n![walk](walk.png)\n\nA walk.\n") == ["walk.png"]
    assert figures_without_command("![walk](walk.png)\n\n(`simulate --plot walk.png`)\n") == []
    assert figures_without_command("```{figure} walk.png\nA walk\n```\n") == ["walk.png"]
    assert figures_without_command("```bash\nls\n```\n\n![walk](walk.png)\n\n(`make demo`)\n") == []
    assert figures_without_command("```bash\nsimulate --plot walk.png\n```\n\n![walk](walk.png)\n") == []


def test_every_figure_comes_with_the_command_that_reproduces_it() -> None:
    bad = {p.name: figures_without_command(p.read_text()) for p in [REPO / "README.md", *DOCS.glob("*.md")]}
    assert not {k: v for k, v in bad.items() if v}, f"figures without their command: {bad}"


def test_every_figure_file_exists() -> None:
    missing = []
    for page in [REPO / "README.md", *DOCS.glob("*.md")]:
        for match in FIGURE.finditer(page.read_text()):
            target = next(g for g in match.groups() if g)
            if not re.match(r"https?://", target) and not (page.parent / target).exists():
                missing.append(f"{page.name}: {target}")
    assert not missing, missing


def test_the_readme_is_a_front_page_whose_links_lead_somewhere() -> None:
    readme = (REPO / "README.md").read_text()
    assert len(readme.splitlines()) < 200
    assert "make demo" in readme and "make test" in readme
    links = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", readme)
    missing = [link for link in links if not re.match(r"https?://", link) and not (REPO / link).exists()]
    assert not missing, f"README links to files that do not exist: {missing}"
    pages = {Path(link).stem for link in links if link.startswith("docs/") and link.endswith(".md")}
    assert pages >= {"getting_started", "interface", "reference", "controller", "integration", "offline_tools",
                     "robustness", "api"}
