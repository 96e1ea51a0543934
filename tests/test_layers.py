"""The house's map: every import points down, and no module imports itself back in a cycle.

Layers, lowest first (README "Layout"): controller <- server <- webui <- rollrace. Inside
`controller` the units are ranked too (CONTROLLER_RANKS); a module may import its own unit
or a unit of a strictly lower rank, never a sibling of the same rank. Imports are read from
the source (AST), lazy ones inside functions included, so a deferred upward import or a
cycle broken only by import order still fails here.
"""

from __future__ import annotations

import ast
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("controller", "server", "webui", "rollrace")

# Lowest first. A unit is a controller sub-package or top-level module.
CONTROLLER_RANKS: tuple[tuple[str, ...], ...] = (
    ("params", "telemetry", "symbolic", "plots", "jsonsafe", "channel_math"),
    ("model", "robot", "laps", "run_inputs"),
    ("track", "policy", "ltr_kinds"),
    ("lowlevel",),
    ("raceline", "mpc", "plants"),
    ("link",),
    ("onboard",),
    ("registry", "recording"),
    ("loop", "sysid", "run_build"),
    ("runfile",),
    ("experiment", "calibrate"),
    ("run_process", "rl", "experiment_table"),
    ("study",),
)
# The same for the server: the store knows nothing of the services, the services nothing of
# the routes. `errors` and `settings` are leaves everything may use.
SERVER_RANKS: tuple[tuple[str, ...], ...] = (
    ("errors", "settings"),
    ("db", "reports"),
    ("services",),
    ("api",),
    ("app",),
)
# webui talks to the server's services, never to its database; the routes (server.api) reach
# the store and the reports through server.services only (errors and settings they may use).
FORBIDDEN = {"webui": ("server.db",), "server.api": ("server.db", "server.reports")}


def module_files(root: Path) -> dict[str, Path]:
    out = {}
    for pkg in LAYERS:
        for path in (root / pkg).rglob("*.py"):
            name = ".".join(path.relative_to(root).with_suffix("").parts)
            out[name.removesuffix(".__init__")] = path
    return out


def _resolve(module: str | None, level: int, here: str, is_pkg: bool) -> str:
    if not level:
        return module or ""
    parts = here.split(".") if is_pkg else here.split(".")[:-1]
    parts = parts[: len(parts) - (level - 1)]
    return ".".join(parts + ([module] if module else []))


def import_graph(root: Path) -> dict[str, set[str]]:
    """module -> the project modules it imports (anywhere in its body)."""
    mods = module_files(root)
    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        is_pkg = path.name == "__init__.py"
        targets: set[str] = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                targets.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = _resolve(node.module, node.level, name, is_pkg)
                for a in node.names:  # `from pkg import submodule` imports the submodule
                    sub = f"{base}.{a.name}"
                    targets.add(sub if sub in mods else base)
            elif (isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) == "import_module"
                  and node.args and isinstance(node.args[0], ast.Constant)):
                targets.add(node.args[0].value)
            elif (isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) == "import_module"
                  and node.args and isinstance(node.args[0], ast.JoinedStr)):
                # f"pkg.sub.{name}": counts as importing the package it names
                head = node.args[0].values[0]
                if isinstance(head, ast.Constant):
                    targets.add(str(head.value).rstrip("."))
        resolved = set()
        for t in targets:
            while t and t not in mods:
                t = t.rpartition(".")[0]
            if t and t != name:
                resolved.add(t)
        graph[name] = resolved
    return graph


def _unit(module: str, ranks) -> tuple[str, int] | None:
    parts = module.split(".")
    if len(parts) < 2:
        return None
    for rank, units in enumerate(ranks):
        if parts[1] in units:
            return parts[1], rank
    return None


def violations(graph: dict[str, set[str]]) -> list[str]:
    """Every upward import, sideways import between same-rank units, forbidden edge and cycle."""
    bad = []
    for mod, targets in sorted(graph.items()):
        top = mod.split(".")[0]
        for t in sorted(targets):
            ttop = t.split(".")[0]
            if LAYERS.index(ttop) > LAYERS.index(top):
                bad.append(f"upward import: {mod} -> {t} ({top} is below {ttop})")
                continue
            for scope, prefixes in FORBIDDEN.items():
                if mod == scope or mod.startswith(scope + "."):
                    bad += [f"forbidden import: {mod} -> {t}" for prefix in prefixes
                            if t == prefix or t.startswith(prefix + ".")]
            if ttop != top or top not in ("controller", "server"):
                continue
            ranks = CONTROLLER_RANKS if top == "controller" else SERVER_RANKS
            here, there = _unit(mod, ranks), _unit(t, ranks)
            if mod.count(".") == 0 or t.count(".") == 0:
                continue  # the package's own __init__
            if here is None or there is None:
                bad.append(f"unranked unit: {mod if here is None else t} (add it to the ranks in tests/test_layers.py)")
            elif here[0] != there[0] and there[1] >= here[1]:
                bad.append(f"upward import inside {top}: {mod} (rank {here[1]}) -> {t} (rank {there[1]})")
    bad += [f"import cycle: {' -> '.join(c)}" for c in cycles(graph)]
    return bad


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan), each as a sorted list."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_repository_imports_only_downward_and_has_no_cycles():
    graph = import_graph(ROOT)
    assert len(graph) > 100  # the walk found the packages
    assert violations(graph) == []


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(textwrap.dedent(text))
    for pkg in LAYERS:
        (tmp_path / pkg).mkdir(exist_ok=True)
        (tmp_path / pkg / "__init__.py").touch()
    return tmp_path


def test_the_check_fails_on_a_planted_upward_import(tmp_path):
    root = _tree(tmp_path, {
        "controller/model.py": "import numpy\n",
        "controller/mpc/__init__.py": "",
        "controller/mpc/solver.py": "from controller.model import f\n",
        # lazy, inside a function: still an import
        "controller/loop.py": "def run():\n    from server.app import create_api\n",
        "server/app.py": "from webui.scene import LiveScene\n",
        "webui/scene.py": "from server.db.store import Store\n",
        "server/db/__init__.py": "",
        "server/db/store.py": "",
    })
    bad = violations(import_graph(root))
    assert "upward import: controller.loop -> server.app (controller is below server)" in bad
    assert "upward import: server.app -> webui.scene (server is below webui)" in bad
    assert "forbidden import: webui.scene -> server.db.store" in bad
    assert not any("controller.mpc.solver" in b for b in bad)  # mpc -> model points down


def test_the_check_fails_on_sideways_imports_and_cycles(tmp_path):
    root = _tree(tmp_path, {
        "controller/raceline/__init__.py": "",
        "controller/raceline/solve.py": "from controller.raceline import files\n",
        "controller/raceline/files.py": "def load():\n    from controller.raceline.solve import Raceline\n",
        "controller/mpc/__init__.py": "",
        "controller/mpc/solver.py": "from controller.plants.base import Plant\n",  # same rank: sideways
        "controller/plants/__init__.py": "",
        "controller/plants/base.py": "",
        "controller/params.py": "from controller.model import f\n",  # rank 0 -> rank 1
        "controller/model.py": "",
    })
    bad = violations(import_graph(root))
    assert "import cycle: controller.raceline.files -> controller.raceline.solve" in bad
    assert any(b.startswith("upward import inside controller: controller.mpc.solver") for b in bad)
    assert any(b.startswith("upward import inside controller: controller.params") for b in bad)


# --- webui and server.api hold no Store ------------------------------------------------------------
# Beyond their imports: webui reads through server.services.reads.Reads and writes through the
# services; the routes reach runs through server.services.runs.RunService and tracks through the
# track service. So no name or attribute `store` appears in their source, and a Store method is
# called only where the package's service offers it, on that service (a receiver named as in
# STORE_DOORS).
STORE_WORDS = ("run", "track", "raceline", "sample", "lap", "stud", "point", "transaction")


def _methods(paths, keep=lambda cls: True) -> set[str]:
    out = set()
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.ClassDef) and keep(node.name):
                out |= {f.name for f in node.body if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))
                        and not f.name.startswith("_")}
    return out


def store_methods(root: Path) -> set[str]:
    """The public methods of server.db's classes that touch stored rows (by name)."""
    return {m for m in _methods((root / "server" / "db").rglob("*.py")) if any(w in m for w in STORE_WORDS)}


# package -> (the receiver's name, the service's module, its class): the one door to stored rows.
STORE_DOORS = {"webui": ("reads", "server/services/reads.py", "Reads"),
               "server.api": ("runs", "server/services/runs.py", "RunService")}


def store_uses(root: Path, package: str = "webui") -> list[str]:
    """Every place in the package's source that holds a store or calls a Store method past
    its service."""
    methods = store_methods(root)
    door, module, cls_name = STORE_DOORS[package]
    offered = _methods([root / module], keep=lambda cls: cls == cls_name)
    bad = []
    for path in sorted((root / package.replace(".", "/")).rglob("*.py")):
        where = path.relative_to(root).as_posix()
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            named = (node.id if isinstance(node, ast.Name) else node.arg if isinstance(node, ast.arg)
                     else node.attr if isinstance(node, ast.Attribute) else None)
            if named in ("store", "_store"):
                bad.append(f"a store in {package}: {where}:{node.lineno} ({named})")
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr in methods:
                recv = node.func.value
                last = recv.attr if isinstance(recv, ast.Attribute) else getattr(recv, "id", None)
                if not (node.func.attr in offered and last == door):
                    bad.append(f"a Store method in {package}: {where}:{node.lineno} ({ast.unparse(node.func)})")
    return bad


def test_webui_holds_no_store_and_calls_no_store_method():
    assert {"get_run", "list_runs", "create_track", "update_track", "save_raceline"} <= store_methods(ROOT)
    assert store_uses(ROOT) == []


def test_the_routes_hold_no_store_and_call_store_methods_on_the_run_service_only():
    assert store_uses(ROOT, "server.api") == []


def test_the_store_check_fails_on_a_planted_store_use(tmp_path):
    root = _tree(tmp_path, {
        "server/db/store.py": """
            class Store:
                def get_run(self, run_id): ...
                def create_track(self, name, data): ...
                def close(self): ...
            """,
        "server/services/reads.py": """
            class Reads:
                def get_run(self, run_id):
                    return self._store.get_run(run_id)
            """,
        "webui/scene.py": """
            class LiveScene:
                def __init__(self, reads, manager):
                    self.reads, self.manager = reads, manager

                def good(self):
                    self.manager.close()  # not a stored row's method
                    return self.reads.get_run(1)

                def bad(self, db):
                    db.create_track("x", {})  # a Store method past the read service
                    return self.reads.create_track("y", {})  # not one Reads offers
            """,
        "webui/replay.py": """
            def rows(live):
                return live.store.get_run(1)
            """,
    })
    bad = store_uses(root)
    assert "a Store method in webui: webui/scene.py:11 (db.create_track)" in bad
    assert "a Store method in webui: webui/scene.py:12 (self.reads.create_track)" in bad
    assert "a store in webui: webui/replay.py:3 (store)" in bad
    assert "a Store method in webui: webui/replay.py:3 (live.store.get_run)" in bad
    assert len(bad) == 4  # the good calls pass


def test_the_check_fails_when_a_route_reaches_past_the_services(tmp_path):
    root = _tree(tmp_path, {
        "server/errors.py": "",
        "server/settings.py": "",
        "server/db/__init__.py": "",
        "server/db/models.py": "",
        "server/reports/__init__.py": "",
        "server/services/__init__.py": "",
        "server/services/runs.py": "from server.db.models import X\n",  # the services may
        "server/api/__init__.py": "",
        "server/api/runs.py": """
            from server.errors import NotFound
            from server.services.runs import X
            from server.settings import Settings
            def report():
                from server.reports import build
            """,
        "server/api/live.py": "from server.db.models import TERMINAL_STATUSES\n",
        "server/app.py": "from server.db.models import X\n",  # the composition root may
    })
    bad = violations(import_graph(root))
    assert bad == ["forbidden import: server.api.live -> server.db.models",
                   "forbidden import: server.api.runs -> server.reports"]


def test_the_routes_store_check_fails_on_a_planted_store_use(tmp_path):
    root = _tree(tmp_path, {
        "server/db/store.py": """
            class Store:
                def get_run(self, run_id): ...
                def get_laps(self, run_id): ...
                def run_generation(self, run_id): ...
            """,
        "server/services/reads.py": "class Reads: ...\n",
        "server/services/runs.py": """
            class RunService:
                def get(self, run_id): ...
                def run_generation(self, run_id): ...
            """,
        "server/api/runs.py": """
            def laps(st, run_id):
                st.runs.get(run_id)
                key = st.runs.run_generation(run_id)  # the service offers it
                return st.store.get_laps(run_id)
            """,
        "server/api/live.py": """
            def live(runs, db):
                runs.get_laps(1)  # not one RunService offers
                return db.get_run(1)
            """,
    })
    bad = store_uses(root, "server.api")
    assert "a store in server.api: server/api/runs.py:5 (store)" in bad
    assert "a Store method in server.api: server/api/runs.py:5 (st.store.get_laps)" in bad
    assert "a Store method in server.api: server/api/live.py:3 (runs.get_laps)" in bad
    assert "a Store method in server.api: server/api/live.py:4 (db.get_run)" in bad
    assert len(bad) == 4  # the service's own calls pass
    assert store_uses(root) == []  # webui is not the routes
