"""Stage discovery over pluggy and the `mifkit` entry-point group.

Built-in stages (`mifkit_plugins.*`) are registered through the very same entry-point group as a
third-party distribution's, so nothing is special about them. A plugin module implements

    @hookimpl
    def register_stages():
        return [MyStage, ...]

and names itself in its distribution's metadata:

    [project.entry-points.mifkit]
    my_plugin = "my_package.stages"

`MIFKIT_PLUGINS` (comma-separated entry-point or distribution names, e.g. `mifkit`) is an
allow-list: when set, every other plugin is ignored, for reproducible runs.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata as md
import os
import types
from dataclasses import dataclass
from typing import Iterable

import pluggy

from mifkit.errors import MifkitError
from mifkit.stages import KIND_BASES, KINDS, Stage

PROJECT = "mifkit"
ENTRY_POINT_GROUP = "mifkit"
ALLOW_ENV = "MIFKIT_PLUGINS"

hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


class Specs:
    @hookspec
    def register_stages(self) -> list[type[Stage]]:  # type: ignore[empty-body]
        """Return the stage classes this plugin provides."""


@dataclass(frozen=True)
class Provider:
    plugin: str  # entry-point name (or module name for plugins registered in code)
    distribution: str
    version: str

    def __str__(self) -> str:
        return f"{self.plugin} ({self.distribution} {self.version})"


@dataclass(frozen=True)
class StageEntry:
    kind: str
    name: str
    cls: type[Stage]
    provider: Provider


class Registry:
    """All stages known to this process, keyed by (kind, name)."""

    def __init__(self) -> None:
        self._entries: dict[tuple[str, str], StageEntry] = {}

    def add(self, cls: type[Stage], provider: Provider) -> None:
        _check_stage_class(cls, provider)
        key = (cls.kind, cls.name)
        if key in self._entries:
            other = self._entries[key]
            raise MifkitError(
                f"two plugins provide the {cls.kind} stage '{cls.name}': {other.provider} and {provider}; "
                f"uninstall one or restrict plugins with {ALLOW_ENV}")
        self._entries[key] = StageEntry(cls.kind, cls.name, cls, provider)

    def get(self, kind: str, name: str) -> StageEntry | None:
        return self._entries.get((kind, name))

    def names(self, kind: str) -> list[str]:
        return sorted(n for k, n in self._entries if k == kind)

    def entries(self) -> list[StageEntry]:
        order = {k: i for i, k in enumerate(KINDS)}
        return sorted(self._entries.values(), key=lambda e: (order.get(e.kind, 99), e.name))


def _check_stage_class(cls: object, provider: Provider) -> None:
    if not isinstance(cls, type) or not issubclass(cls, Stage):
        raise MifkitError(f"plugin {provider} registered {cls!r}, which is not a mifkit Stage subclass")
    if cls.kind not in KIND_BASES or not issubclass(cls, KIND_BASES[cls.kind]):
        raise MifkitError(f"plugin {provider}: stage {cls.__name__} must subclass one of "
                          f"{', '.join(b.__name__ for b in KIND_BASES.values())}")
    if not cls.name or not isinstance(cls.name, str):
        raise MifkitError(f"plugin {provider}: stage {cls.__name__} has no `name`")
    if not dataclasses.is_dataclass(cls.Params):
        raise MifkitError(f"plugin {provider}: {cls.__name__}.Params must be a dataclass")


def _allow_list() -> set[str] | None:
    raw = os.environ.get(ALLOW_ENV)
    if raw is None or not raw.strip():
        return None
    return {part.strip() for part in raw.split(",") if part.strip()}


def _entry_points() -> list[md.EntryPoint]:
    """Entry points of the group, sorted by name. The same distribution seen twice (an editable
    install beside a build folder) counts once; two distributions using one name is an error,
    since keeping either would silently hide the other's stages."""
    seen: dict[str, md.EntryPoint] = {}
    for ep in md.entry_points(group=ENTRY_POINT_GROUP):
        other = seen.get(ep.name)
        if other is None:
            seen[ep.name] = ep
            continue
        dist_a = other.dist.name if other.dist is not None else "?"
        dist_b = ep.dist.name if ep.dist is not None else "?"
        if dist_a != dist_b:
            raise MifkitError(f"two distributions register the entry point name '{ep.name}': {dist_a} "
                              f"({other.value}) and {dist_b} ({ep.value}); rename one",
                              key=f"entry point {ENTRY_POINT_GROUP}:{ep.name}")
    return [seen[name] for name in sorted(seen)]


def build_registry(extra_plugins: Iterable[types.ModuleType | object] = (), *,
                   use_entry_points: bool = True) -> Registry:
    """Load every allowed plugin and collect its stages. Deterministic: plugins sorted by name."""
    pm = pluggy.PluginManager(PROJECT)
    pm.add_hookspecs(Specs)
    providers: dict[str, Provider] = {}
    allow = _allow_list()
    matched = 0  # entry points the allow-list let through
    if use_entry_points:
        for ep in _entry_points():
            dist = ep.dist.name if ep.dist is not None else "?"
            version = ep.dist.version if ep.dist is not None else "?"
            if allow is not None and ep.name not in allow and dist not in allow:
                continue
            provider = Provider(ep.name, dist, version)
            try:
                module = ep.load()
            except (Exception, SystemExit) as err:  # any import failure of third-party code is a user-facing
                # error; a plugin calling sys.exit() must not end mifkit without a word
                raise MifkitError(
                    f"plugin '{ep.name}' ({ep.value}, distribution {dist} {version}) failed to import: "
                    f"{type(err).__name__}: {err}; fix or uninstall it, or leave it out with {ALLOW_ENV}",
                    key=f"entry point {ENTRY_POINT_GROUP}:{ep.name}") from None
            pm.register(module, name=ep.name)
            providers[ep.name] = provider
            matched += 1
    for plugin in extra_plugins:
        name = getattr(plugin, "__name__", type(plugin).__name__)
        pm.register(plugin, name=name)
        providers[name] = Provider(name, "(registered in code)", "-")
    registry = Registry()
    for impl in sorted(pm.hook.register_stages.get_hookimpls(), key=lambda i: i.plugin_name):
        provider = providers[impl.plugin_name]
        try:
            classes = impl.function()
        except (Exception, SystemExit) as err:
            raise MifkitError(f"plugin {provider}: register_stages() failed: {type(err).__name__}: {err}") from None
        if classes is None:
            classes = []
        if not isinstance(classes, (list, tuple)):
            raise MifkitError(f"plugin {provider}: register_stages() returned {type(classes).__name__}; "
                              f"expected a list of Stage classes")
        for cls in classes:
            registry.add(cls, provider)
    if allow is not None and use_entry_points and not matched:
        available = ", ".join(f"{ep.name} ({ep.dist.name if ep.dist is not None else '?'})"
                              for ep in _entry_points()) or "(none installed)"
        raise MifkitError(f"{ALLOW_ENV}={os.environ.get(ALLOW_ENV)!r} matches no installed plugin; "
                          f"entry points of group '{ENTRY_POINT_GROUP}': {available}", key=ALLOW_ENV)
    return registry
