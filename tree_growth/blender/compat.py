"""The one place that knows how Blender's Python API differs between 4.2 and 5.2.

Everything else in the add-on calls these helpers instead of checking versions itself.
"""
from __future__ import annotations


def _interface_input(mod, identifier):
    """5.1+: a geometry-nodes modifier exposes its inputs as ``mod.properties.inputs.<id>``."""
    props = getattr(mod, "properties", None)
    if props is None:
        return None
    return getattr(props.inputs, identifier)


def set_modifier_input(mod, identifier: str, value) -> None:
    """Set a geometry-nodes modifier input by its socket identifier (e.g. ``Socket_1``)."""
    item = _interface_input(mod, identifier)
    if item is None:
        mod[identifier] = value  # 4.2 - 5.0: ID properties on the modifier
    else:
        item.value = value


def get_modifier_input(mod, identifier: str):
    item = _interface_input(mod, identifier)
    return mod[identifier] if item is None else item.value
