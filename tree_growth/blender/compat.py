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


def draw_modifier_input(layout, mod, identifier: str, text: str) -> None:
    """Draw a geometry-nodes modifier input in a panel, as the modifier's own panel does."""
    item = _interface_input(mod, identifier)
    if item is None:
        layout.prop(mod, f'["{identifier}"]', text=text)
    else:
        layout.prop(item, "value", text=text)


def make_first_uv_map_active(mesh) -> None:
    """A UV map made by geometry nodes is not the active one in 5.2's evaluated mesh (5.0 made it
    active), and exporters (OBJ, FBX, USD) write only the active UV map: activate the first."""
    if len(mesh.uv_layers) and mesh.uv_layers.active is None:
        mesh.uv_layers.active = mesh.uv_layers[0]


def node_socket(sockets, name):
    """The enabled socket called ``name`` of a node's inputs or outputs (or the one at
    index ``name``). 4.2 - 5.0 keep a socket per data type on nodes such as Random Value,
    Compare or Mix and disable the unused ones; 5.2 has only the chosen type's sockets.
    Shader sockets once called "Fac" are named "Factor" in 5.x (identifier still "Fac")."""
    if isinstance(name, int):
        return sockets[name]
    for sock in sockets:  # the name, else the identifier (5.x renamed "Fac" to "Factor")
        if sock.name == name and getattr(sock, "enabled", True):
            return sock
    for sock in sockets:
        if sock.identifier == name and getattr(sock, "enabled", True):
            return sock
    raise KeyError(name)
