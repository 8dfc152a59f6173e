"""The plugin registry: registration, clear errors, third-party entry points."""

from __future__ import annotations

from importlib.metadata import EntryPoint

import pytest

import topomap.registry as registry_module
from topomap.errors import InputError
from topomap.registry import Registry


def test_register_create_and_unknown_name():
    r: Registry[int] = Registry("things")
    r.register("one")(lambda: 1)
    assert r.create("one") == 1 and "one" in r and list(r) == ["one"]
    with pytest.raises(InputError, match="unknown things 'two' \\(choices: one\\)"):
        r.get("two")
    with pytest.raises(ValueError, match="already registered"):
        r.register("one")(lambda: 2)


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
    assert r.create("plugin", width=16).width == 16
