# SPDX-License-Identifier: GPL-3.0-or-later
"""Drivers from shape-key values, built by one helper with a recognisable prefix."""

from __future__ import annotations

import bpy

DRIVER_VARIABLE = "weight"


def shape_key_path(name: str) -> str:
    """RNA path of a shape key's value, with quotes in the name escaped."""
    escaped = name.replace("\\", "\\\\").replace('"', '\\"')
    return f'key_blocks["{escaped}"].value'


def drive_from_shape_key(
    owner: bpy.types.bpy_struct,
    prop: str,
    key: bpy.types.Key,
    shape_name: str,
    expression: str = DRIVER_VARIABLE,
) -> bpy.types.FCurve:
    """Make ``owner.prop`` follow a shape key's value (idempotent: an existing driver is reset)."""
    fcurve = owner.driver_add(prop)
    driver = fcurve.driver
    while driver.variables:
        driver.variables.remove(driver.variables[0])
    while fcurve.modifiers:
        fcurve.modifiers.remove(fcurve.modifiers[0])
    driver.type = "SCRIPTED"
    variable = driver.variables.new()
    variable.name = DRIVER_VARIABLE
    variable.type = "SINGLE_PROP"
    target = variable.targets[0]
    target.id_type = "KEY"
    target.id = key
    target.data_path = shape_key_path(shape_name)
    driver.expression = expression
    return fcurve
