"""The task-file schema (hybridgen.spec.schema): generated docs are current, and the schema agrees
with the interface (gains) and with the symbolic registries (constraint / coordinate parameters)."""

import dataclasses
import json
import os

import pytest

from hybridgen import interface
from hybridgen.spec import schema
from hybridgen.spec.task import TASKS_DIR, load_spec, task_names
from hybridgen.symbolic.constraint import CONSTRAINTS
from hybridgen.symbolic.coordinates import COORDINATES


def test_generated_docs_are_current():
    for path, text in schema.outputs().items():
        assert os.path.isfile(path), f"{path} missing: run python -m hybridgen.spec.schema"
        with open(path, encoding="utf-8") as fh:
            assert fh.read() == text, f"{path} is stale: run python -m hybridgen.spec.schema"
    assert schema.main(["--check"]) == 0


def test_gains_section_derives_from_interface():
    keys = schema.SECTIONS["gains"]
    assert [k.name for k in keys] == [f.name for f in interface.GAINS]
    for k, f in zip(keys, interface.GAINS):
        # a safe default derived from the task is documented by its rule (interface.SAFE_DEFAULTS)
        default = f"from the task: {interface.SAFE_DEFAULTS[f.name][1]}" if f.name in interface.SAFE_DEFAULTS \
            else f.default
        assert (k.default, k.unit, k.doc) == (default, f.unit, f.doc)


def test_requirements_section_derives_from_interface():
    keys = schema.SECTIONS["requirements"]
    assert [k.name for k in keys] == [f.name for f in interface.REQUIREMENTS]
    for k, f in zip(keys, interface.REQUIREMENTS):
        assert (k.default, k.unit, k.kind) == (f.default, f.unit, "numbers" if f.shape else "number")


@pytest.mark.parametrize("types, registry, size", [(schema.CONSTRAINT_TYPES, CONSTRAINTS, "m"),
                                                   (schema.COORDINATE_TYPES, COORDINATES, "size")])
def test_schema_matches_registries(types, registry, size):
    """Every registry type is in the schema with the same parameters and defaults (and the same m)."""
    assert list(types) == list(registry)
    for name, entry in types.items():
        cls = registry[name]
        assert cls.type == name
        fields = {f.name: f for f in dataclasses.fields(cls) if f.name != "frame"}
        params = {p.name: p for p in entry[-1]}
        assert set(fields) == set(params), name
        for pname, p in params.items():
            default = fields[pname].default
            if p.required:
                continue
            want = tuple(default) if isinstance(default, (list, tuple)) else default
            assert p.default == want, (name, pname)
        if size == "m" and entry[1] is not None:
            assert cls.m == entry[1]


def test_json_schema_covers_every_key():
    doc = json.loads(open(os.path.join(schema.DOCS, "task-format.schema.json"), encoding="utf-8").read())
    assert doc["$schema"].startswith("https://json-schema.org/")
    assert set(doc["properties"]) == {k.name for k in schema.TOP}
    assert set(doc["required"]) == {"robot", "constraint", "coordinate", "reference"}
    for section in ("reference", "initial", "gains", "control", "simulation"):
        assert set(doc["properties"][section]["properties"]) == {k.name for k in schema.SECTIONS[section]}
    plane = [v for v in doc["properties"]["constraint"]["oneOf"][1]["oneOf"]
             if v["properties"]["type"] == {"const": "plane"}][0]
    assert set(plane["properties"]) == {"type", "frame", "point", "normal"}


def test_markdown_states_rules():
    md = schema.markdown()
    for needle in ("constraint[k].normal", "simulation.duration", "gains.As1", "C identifier", "math",
                   f"{schema.MAX_STEPS:,}", "Hurwitz"):
        assert needle in md


@pytest.mark.parametrize("name", task_names())
def test_shipped_tasks_load_as_frozen_specs(name):
    spec = load_spec(name)
    assert spec.name == name and spec.source == os.path.join(TASKS_DIR, f"{name}.toml")
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.name = "other"
    assert all(c.type in schema.CONSTRAINT_TYPES for c in spec.constraints)
    assert len(spec.z1d) == spec.nz and len(spec.lamd) == spec.m
