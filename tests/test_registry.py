"""The plugin registry: registration, clear errors, third-party entry points."""

from __future__ import annotations

from importlib.metadata import EntryPoint

import pytest

import topomap.registry as registry_module
from topomap.errors import InputError
from topomap.registry import Registry


def test_add_get_and_unknown_name():
    r: Registry[int] = Registry("things")
    assert r.add("one", 1) == 1
    assert r.get("one") == 1 and "one" in r and list(r) == ["one"] and r.names() == ["one"]
    with pytest.raises(InputError, match="unknown things 'two' \\(choices: one\\)"):
        r.get("two")
    with pytest.raises(ValueError, match="already registered"):
        r.add("one", 2)
    r.add("one", 1)  # the same entry again is no conflict
    with pytest.raises(ValueError, match="bad things name"):
        r.add(" one", 3)


def test_decorator_registers_the_object_unchanged():
    r: Registry[type] = Registry("things")

    @r.register("cls")
    class Thing:
        pass

    assert r.get("cls") is Thing


def test_third_party_entry_point_is_loaded(monkeypatch):
    """A package declaring ``[project.entry-points."topomap.things"]`` is found by name."""
    ep = EntryPoint(
        name="plugin",
        value="topomap.signatures.thumbnail:ThumbnailSignature",
        group="topomap.things",
    )

    def fake_entry_points(*, group):
        return [ep] if group == "topomap.things" else []

    monkeypatch.setattr(registry_module, "entry_points", fake_entry_points)
    r: Registry[object] = Registry("things")
    assert "plugin" in r
    assert r.get("plugin")(width=16).width == 16
