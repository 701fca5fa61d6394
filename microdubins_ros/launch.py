"""A small Python launcher: each node is its own process with ``--ros-args --params-file``.

The launch configuration is one YAML file holding both the launcher settings (a ``launch:``
block) and ordinary ROS 2 parameter blocks (every other top-level key, e.g. ``/**``,
``simulator``, ``planner``), which are written unchanged to a params file given to every node.
Before anything starts, the file is refused (one line, exit 2) for a block that names no node, a
parameter no node declares (with a "did you mean", read from the node modules' source:
``core/node_source.py``); a module that runs to its end without starting ROS is not a node and
exits 2 (``launch_child``).  Children run in their own
process groups; SIGINT/SIGTERM to the launcher are forwarded to them, and after ``stop_timeout``
seconds any survivor is SIGKILLed.  A node that dies is restarted if it has ``respawn: true``, at
most ``respawn_max`` times in a row, each wait twice the last (``respawn_delay`` doubling up to
``respawn_delay_max``; a node that stayed up ``STABLE_AFTER`` seconds starts afresh); otherwise
the others are stopped and the launcher exits with status 1.  With a namespace (``launch.namespace``
or ``microdubins launch --namespace``) every node starts in it, its parameter block still applied
(the params file names it by its namespaced name) and ``/clock`` and ``/diagnostics`` remapped
into it (``core/names``).  A node that exits with status 2
refused its configuration: it is never respawned, the others are stopped and the launcher exits
with status 2.  When a field driver dies (or had to be SIGKILLed on stop) the launcher writes
field 0 to its port first (``zero_coil``).  The run folder (params file, the planner's goal
record) holds the launcher's pid; one left by a launcher that died (SIGKILL) is removed by the
next launcher.  ROS-free: only the
children import rclpy.
"""
from __future__ import annotations

import importlib.util
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, TextIO

import yaml

from .core import transport
from .core.amplifier import DeviceFault, LineSettings, write_zero
from .core.names import check_namespace, ros_args
from .core.node_source import is_ros_parameter, read_node_source, suggest
from .core.run_dir import new_run_dir
from .core.yaml_file import read_yaml

DEFAULT_CONFIG = "default.yaml"
#: Exit status of a node that refused its configuration (``nodes/runner.CONFIG_ERROR``).
CONFIG_ERROR = 2
#: The node module that owns the coil amplifier's port: when its process dies the launcher
#: writes field 0 to that port itself (``zero_coil``).
FIELD_DRIVER_MODULE = "microdubins_ros.nodes.field_driver"
#: Seconds a respawned node must stay up for its next death to count as the first again.
STABLE_AFTER = 30.0


class ConfigError(ValueError):
    """The launch configuration is invalid (one-line message)."""


@dataclass(frozen=True)
class NodeSpec:
    """One node to launch."""

    name: str
    module: str
    enabled: bool = True
    respawn: bool = False
    respawn_delay: float = 0.5  # s before the first respawn; doubles with each one in a row
    respawn_max: int = 5  # respawns in a row (0 = unlimited)
    respawn_delay_max: float = 10.0  # s: the cap of the doubling
    args: tuple[str, ...] = ()

    def backoff(self, streak: int) -> float:
        """Seconds before respawn number ``streak + 1`` in a row."""
        return min(self.respawn_delay * 2.0 ** min(streak, 60), max(self.respawn_delay, self.respawn_delay_max))


@dataclass(frozen=True)
class LaunchConfig:
    """The parsed launch file: nodes, ROS parameter blocks and extra sections (e.g. ``demo``)."""

    nodes: tuple[NodeSpec, ...]
    params: dict[str, Any]
    stop_timeout: float = 5.0
    extra: dict[str, Any] = field(default_factory=dict)
    source: str = ""
    namespace: str = ""   # "" (the root) or "/lab1": every node's namespace (core/names)

    @property
    def enabled(self) -> tuple[NodeSpec, ...]:
        return tuple(n for n in self.nodes if n.enabled)

    def node_params(self, name: str) -> dict[str, Any]:
        """Parameters a node gets from the ``/**`` block and its own block (own wins)."""
        out: dict[str, Any] = {}
        for key in ("/**", name, f"/{name}"):
            out.update((self.params.get(key) or {}).get("ros__parameters", {}) or {})
        return out


def bundled_config(name: str = DEFAULT_CONFIG) -> Path:
    """Path of a config shipped with the package (package data; works editable or installed)."""
    ref = resources.files("microdubins_ros") / "config" / name
    path = Path(str(ref))
    if path.is_file():
        return path
    repo = Path(__file__).resolve().parent.parent / "config" / name  # source checkout fallback
    if repo.is_file():
        return repo
    raise ConfigError(f"bundled config {name!r} not found")


def _bool(where: str, v: Any) -> bool:
    if not isinstance(v, bool):
        raise ConfigError(f"{where} must be true or false, got {v!r}")
    return v


def _number(where: str, v: Any, lo: float = 0.0) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not v >= lo:
        raise ConfigError(f"{where} must be a number >= {lo:g}, got {v!r}")
    return float(v)


def parse_config(data: Any, source: str = "<config>") -> LaunchConfig:
    """Validate a loaded launch YAML document."""
    if not isinstance(data, dict) or not isinstance(data.get("launch"), dict):
        raise ConfigError(f"{source}: needs a top-level 'launch:' mapping")
    launch = dict(data["launch"])
    nodes_raw = launch.pop("nodes", None)
    if not isinstance(nodes_raw, dict) or not nodes_raw:
        raise ConfigError(f"{source}: launch.nodes must map node names to settings")
    delay = _number("launch.respawn_delay", launch.pop("respawn_delay", 0.5))
    delay_max = _number("launch.respawn_delay_max", launch.pop("respawn_delay_max", 10.0))
    most = _count("launch.respawn_max", launch.pop("respawn_max", 5))
    stop_timeout = _number("launch.stop_timeout", launch.pop("stop_timeout", 5.0))
    namespace = launch.pop("namespace", "")
    try:
        namespace = check_namespace(namespace if isinstance(namespace, str) else repr(namespace))
    except ValueError as exc:
        raise ConfigError(f"{source}: launch.namespace: {exc}") from None
    nodes = []
    for name, spec in nodes_raw.items():
        where = f"launch.nodes.{name}"
        if not isinstance(name, str) or not name.isidentifier():
            raise ConfigError(f"{where}: node names must be identifiers")
        spec = dict(spec or {})
        module = spec.pop("module", None)
        if not isinstance(module, str) or not module:
            raise ConfigError(f"{where}.module must name a Python module")

        args = spec.pop("args", []) or []
        if not isinstance(args, list) or not all(isinstance(a, (str, int, float)) for a in args):
            raise ConfigError(f"{where}.args must be a list of strings")
        node = NodeSpec(name, module, _bool(f"{where}.enabled", spec.pop("enabled", True)),
                        _bool(f"{where}.respawn", spec.pop("respawn", False)),
                        _number(f"{where}.respawn_delay", spec.pop("respawn_delay", delay)),
                        _count(f"{where}.respawn_max", spec.pop("respawn_max", most)),
                        _number(f"{where}.respawn_delay_max", spec.pop("respawn_delay_max", delay_max)),
                        tuple(str(a) for a in args))
        if spec:
            raise ConfigError(f"{where}: unknown settings {', '.join(map(str, spec))}")
        nodes.append(node)
    params = {k: v for k, v in data.items() if k != "launch"}
    for key, block in params.items():
        if not isinstance(block, dict) or not isinstance(block.get("ros__parameters", {}), dict) \
                or set(block) - {"ros__parameters"}:
            raise ConfigError(f"{source}: block {key!r} must hold only 'ros__parameters:'")
    for node in nodes:
        if node.enabled and not _module_exists(node.module):
            raise ConfigError(f"{source}: launch.nodes.{node.name}.module: no Python module named {node.module!r}")
    check_parameter_blocks(params, nodes, source)
    _resolve_files(params, Path(source).parent if source != "<config>" else Path.cwd())
    return LaunchConfig(tuple(nodes), params, stop_timeout, launch, source, namespace)


#: Parameters naming a file: a relative path means relative to the launch file's folder (as a
#: Nav2 map YAML names its image), so a config and its arena travel together.
FILE_PARAMETERS = ("arena_file",)


def _resolve_files(params: dict[str, Any], base: Path) -> None:
    """Make the relative paths of ``FILE_PARAMETERS`` in every block absolute against ``base``."""
    for block in params.values():
        values = block.get("ros__parameters") or {}
        for name in FILE_PARAMETERS:
            value = values.get(name)
            if isinstance(value, str) and value and not Path(value).is_absolute():
                values[name] = str((base / value).resolve())


def _count(where: str, v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise ConfigError(f"{where} must be a whole number >= 0, got {v!r}")
    return v


def _names(block: dict[str, Any], prefix: str = "") -> list[str]:
    """Parameter names of a ``ros__parameters`` mapping (nested mappings as ``a.b``, as ROS reads them)."""
    out = []
    for key, value in block.items():
        name = f"{prefix}{key}"
        out.extend(_names(value, name + ".") if isinstance(value, dict) else [name])
    return out


def check_parameter_blocks(params: dict[str, Any], nodes: list[NodeSpec], source: str) -> None:
    """ConfigError for a block naming no node or a parameter its node(s) do not declare.

    A wildcard block (``/**``) reaches every node, so its names are checked against all of them;
    a node whose module's parameters cannot be read from its source is not checked.
    """
    declared = {n.name: read_node_source(n.module).parameters for n in nodes}
    for key, block in params.items():
        key = str(key)
        if "*" in key:
            if any(v is None for v in declared.values()):
                continue
            known: frozenset[str] = frozenset().union(*(v for v in declared.values() if v is not None))
            whose = "no node of launch.nodes declares a parameter"
        else:
            name = key.removeprefix("/")
            if name not in declared:
                raise ConfigError(f"{source}: parameter block {key!r} names no node of launch.nodes"
                                  f"{suggest(name, declared)}")
            found = declared[name]
            if found is None:
                continue
            known, whose = found, f"node {name} declares no parameter"
        for param in _names((block or {}).get("ros__parameters") or {}):
            if param not in known and not is_ros_parameter(param):
                raise ConfigError(f"{source}: {key}.ros__parameters.{param}: {whose} {param!r}"
                                  f"{suggest(param, known)}")


def _module_exists(name: str) -> bool:
    """True if ``name`` can be imported (without importing it)."""
    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError):
        return False


def bundled_configs() -> dict[str, str]:
    """The bundled launch configs (files with a ``launch:`` block): name -> its first comment
    line (what ``microdubins configs`` lists), by name."""
    folder = bundled_config().parent
    found: dict[str, str] = {}
    for path in sorted(folder.glob("*.yaml")):
        try:
            text = path.read_text()
            data = read_yaml(path, "config", ConfigError)
        except (OSError, ConfigError):
            continue
        if isinstance(data, dict) and "launch" in data:
            found[path.name] = _about(text)
    return found


_BOILERPLATE = re.compile(r"^microdubins launch configuration[:,]?\s*|\s*\(format: [^)]*\)\.?")


def _about(text: str, width: int = 80) -> str:
    """A config's one-line description: the first sentence of its header comment that says more
    than "this is a launch configuration" (the header's boilerplate removed)."""
    paragraphs, lines = [], []
    for line in text.splitlines():
        if not line.startswith("#"):
            break
        body = line.lstrip("#").strip()
        if body:
            lines.append(body)
        elif lines:
            paragraphs.append(" ".join(lines))
            lines = []
    paragraphs.append(" ".join(lines))
    for paragraph in paragraphs:
        rest = _BOILERPLATE.sub("", paragraph).strip()
        if rest and not rest.startswith("The `launch:` block"):
            sentence = re.split(r"\.\s+|\s{2,}", rest)[0].rstrip(".")
            return sentence if len(sentence) <= width else sentence[:width - 1].rstrip() + "…"
    return ""


def resolve_config(name: str | os.PathLike[str] | None) -> Path:
    """The launch file ``name`` means: an existing path, else a bundled config of that name
    (``fleet3.yaml`` or ``fleet3``) when it is a bare name; ConfigError naming the bundled ones."""
    if name is None:
        return bundled_config()
    path = Path(name)
    if path.exists() or len(path.parts) != 1:
        return path
    for candidate in (path.name, f"{path.name}.yaml"):
        try:
            return bundled_config(candidate)
        except ConfigError:
            continue
    names = ", ".join(bundled_configs())
    raise ConfigError(f"cannot read config '{name}': no such file, and no bundled config of that "
                      f"name (bundled: {names}; 'microdubins configs' lists them)")


def load_config(path: str | os.PathLike[str] | None = None) -> LaunchConfig:
    """Read and validate a launch file: a path, or a bundled config's name (the bundled default
    when ``path`` is None)."""
    p = resolve_config(path)
    return parse_config(read_yaml(p, "config", ConfigError), str(p))


class _PlainDumper(yaml.SafeDumper):
    """A dumper that writes a value used twice twice (rcl's params-file parser has no aliases)."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


def namespaced_params(params: dict[str, Any], namespace: str) -> dict[str, Any]:
    """The parameter blocks with each node's block keyed by its fully qualified name in
    ``namespace`` (``planner`` -> ``/lab1/planner``: rcl matches a block to the node's full
    name, so ``-r __ns:=`` alone leaves every block unapplied); wildcard blocks as they are."""
    if not namespace:
        return params
    return {key if "*" in str(key) else f"{namespace}/{str(key).removeprefix('/')}": block
            for key, block in params.items()}


def write_params(config: LaunchConfig, directory: str | os.PathLike[str]) -> Path:
    """Write the ROS parameter blocks as a params file in ``directory`` (for the nodes'
    namespace); its path."""
    path = Path(directory) / "params.yaml"
    path.write_text(yaml.dump(namespaced_params(config.params, config.namespace), Dumper=_PlainDumper,
                              sort_keys=False))
    return path


def launch_env(base: dict[str, str] | None = None) -> dict[str, str]:
    """Environment of the children: DDS on loopback unless the user chose otherwise (discovery
    and, through the bundled Fast DDS profile, every socket: ``core.transport``).  ConfigError if
    it asks for DDS security this Fast DDS lacks."""
    env = dict(os.environ if base is None else base)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.update(transport.loopback_env(env))
    refusal = transport.security_refusal(env)
    if refusal:
        raise ConfigError(refusal)
    env["PYTHONUNBUFFERED"] = "1"
    env["MICRODUBINS_PARENT_PID"] = str(os.getpid())  # nodes stop themselves if we die
    return env


def zero_coil(config: LaunchConfig, spec: NodeSpec) -> str:
    """Write field 0 to the port of the field driver ``spec`` (its process is gone: whatever it
    wrote last may still drive the coil), from its parameters in ``config``; one line saying
    what happened, for the launcher's log."""
    params = config.node_params(spec.name)
    port = params.get("port", "")
    try:
        line = write_zero(LineSettings.from_params(params))
    except (DeviceFault, ValueError) as exc:
        return f"[launch] {spec.name} is gone and field 0 could NOT be written to its port {port!r}: {exc}"
    return f"[launch] {spec.name} is gone: field 0 written to {port} ({line.decode(errors='replace').strip()!r})"


class _Child:
    """A running node process and its log-forwarding thread."""

    def __init__(self, spec: NodeSpec, params: Path, env: dict[str, str], sink: Callable[[str], None],
                 namespace: str = ""):
        self.spec = spec
        cmd = [sys.executable, "-m", "microdubins_ros.launch_child", spec.module, *spec.args,
               "--ros-args", "--params-file", str(params), "-r", f"__node:={spec.name}", *ros_args(namespace)]
        self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, env=env, start_new_session=True)
        self.started = time.monotonic()
        self.thread = threading.Thread(target=self._pump, args=(sink,), daemon=True)
        self.thread.start()

    def _pump(self, sink: Callable[[str], None]) -> None:
        assert self.proc.stdout is not None
        for raw in iter(self.proc.stdout.readline, b""):
            sink(f"[{self.spec.name}] {raw.decode(errors='replace').rstrip()}")
        self.proc.stdout.close()

    def signal(self, sig: int) -> None:
        try:
            os.killpg(self.proc.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass


class Launcher:
    """Starts, watches, respawns and stops the nodes of a ``LaunchConfig``."""

    def __init__(self, config: LaunchConfig, out: TextIO | None = None,
                 env: dict[str, str] | None = None) -> None:
        self.config = config
        self.env = launch_env(env)
        self._out = out if out is not None else sys.stdout
        self._out_lock = threading.Lock()
        self._tmp = new_run_dir()
        self.params_file = write_params(config, self._tmp.name)
        self.env["MICRODUBINS_RUN_DIR"] = self._tmp.name  # outlives respawns (nodes/runner.RUN_DIR_ENV)
        self.children: dict[str, _Child] = {}
        self.respawns: dict[str, int] = {}  # every respawn of each node
        self._streak: dict[str, int] = {}  # respawns in a row (since the node last stayed up STABLE_AFTER)
        self._due: dict[str, float] = {}
        self._stop = threading.Event()
        self.exit_code: int | None = None
        self._zeroed: set[int] = set()   # pids of dead field drivers whose port got field 0 from us

    def _sink(self, line: str) -> None:
        with self._out_lock:
            self._out.write(line + "\n")
            self._out.flush()

    def start(self) -> None:
        """Start every enabled node."""
        if not self.config.enabled:
            raise ConfigError("no node is enabled")
        for spec in self.config.enabled:
            self._spawn(spec)

    def _spawn(self, spec: NodeSpec, respawn: bool = False) -> None:
        env = self.env | {"MICRODUBINS_RESPAWN": "1"} if respawn else self.env
        self.children[spec.name] = _Child(spec, self.params_file, env, self._sink, self.config.namespace)
        self._sink(f"[launch] started {spec.name} (pid {self.children[spec.name].proc.pid})")

    def _zero_after(self, child: _Child, rc: int) -> None:
        """A field driver exited (not a refused configuration: it never owned the port): write
        field 0 to its port, once per process, before anything else happens."""
        if child.spec.module == FIELD_DRIVER_MODULE and rc != CONFIG_ERROR and child.proc.pid not in self._zeroed:
            self._zeroed.add(child.proc.pid)
            self._sink(zero_coil(self.config, child.spec))

    def request_stop(self, *_: Any) -> None:
        """Ask ``run`` to stop every node (safe from a signal handler)."""
        self._stop.set()

    def poll(self) -> int | None:
        """One supervision step: respawn or fail on dead nodes; an exit code when finished."""
        now = time.monotonic()
        for name, child in list(self.children.items()):
            rc = child.proc.poll()
            if rc is None or name in self._due:
                continue
            self._zero_after(child, rc)   # before the others are stopped or it is respawned
            if rc == CONFIG_ERROR:
                self._sink(f"[launch] {name} refused its configuration (exit status 2, see its line "
                           "above); stopping the others")
                return CONFIG_ERROR
            delay = self._respawn_delay(child, now)
            if delay is None:
                return 1
            self._sink(f"[launch] {name} exited with status {rc}; respawning in {delay:g} s")
            self._due[name] = now + delay
        for name, due in list(self._due.items()):
            if now >= due:
                del self._due[name]
                self._spawn(self.children[name].spec, respawn=True)
        return None

    def _respawn_delay(self, child: _Child, now: float) -> float | None:
        """Seconds until ``child`` (dead) is respawned, or None (one line said why) if it is not."""
        spec, rc = child.spec, child.proc.returncode
        if now - child.started >= STABLE_AFTER:
            self._streak[spec.name] = 0
        streak = self._streak.get(spec.name, 0)
        if not spec.respawn:
            self._sink(f"[launch] {spec.name} exited with status {rc}; stopping the others")
            return None
        if spec.respawn_max and streak >= spec.respawn_max:
            self._sink(f"[launch] {spec.name} exited with status {rc} after {streak} respawns in a row "
                       f"(respawn_max {spec.respawn_max}); stopping the others")
            return None
        self._streak[spec.name] = streak + 1
        self.respawns[spec.name] = self.respawns.get(spec.name, 0) + 1
        return spec.backoff(streak)

    def run(self, period: float = 0.05) -> int:
        """Supervise until a stop request or an unrecoverable death; stop all; exit status."""
        code = 0
        while not self._stop.wait(period):
            rc = self.poll()
            if rc is not None:
                code = rc
                break
        self.stop()
        self.exit_code = code
        return code

    def stop(self) -> None:
        """SIGINT every child; SIGKILL whatever is still alive after ``stop_timeout``."""
        self._due.clear()
        for child in self.children.values():
            if child.proc.poll() is None:
                child.signal(signal.SIGINT)
        deadline = time.monotonic() + max(0.1, self.config.stop_timeout - 0.5)
        for child in self.children.values():
            try:
                child.proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                self._sink(f"[launch] {child.spec.name} did not stop in time: SIGKILL")
        for child in self.children.values():
            if child.proc.poll() is None:
                child.signal(signal.SIGKILL)
            child.proc.wait()
            child.thread.join(timeout=1.0)
            if child.proc.returncode != 0:   # killed, or died: it may not have written field 0
                self._zero_after(child, child.proc.returncode)
        self._tmp.cleanup()

    def pids(self) -> dict[str, int]:
        """Process ids of the running children."""
        return {n: c.proc.pid for n, c in self.children.items() if c.proc.poll() is None}
