"""The documented config lists every key the loader knows, and every shipped config loads."""

import tomllib

import pytest
from conftest import ROOT

from companion.config import run_schema
from companion.config import settings as config
from companion.shells.runconfig import load_run_config
from companion.sim.scenario import load_scenario

DOC = tomllib.loads((ROOT / "configs" / "companion.toml").read_text())
SECTIONS = {**run_schema.SCHEMAS, "lqr": config.LQR_SCHEMA, "l1": config.L1_SCHEMA,
            "linear": config.LINEAR_SCHEMA, "npfg": config.NPFG_SCHEMA}


@pytest.mark.parametrize("section", sorted(SECTIONS))
def test_documented_config_has_every_key(section) -> None:
    assert set(DOC[section]) == set(SECTIONS[section])


@pytest.mark.parametrize("name", ["companion.toml", "arduplane.toml", "px4.toml"])
def test_shipped_configs_load(name) -> None:
    load_run_config(str(ROOT / "configs" / name))


@pytest.mark.parametrize("path", sorted((ROOT / "configs" / "scenarios").glob("*.toml")),
                         ids=lambda p: p.name)
def test_scenarios_load(path) -> None:
    assert load_scenario(path).paper in ("S1", "S2", "S3")


def test_formats_doc_lists_every_scenario_key() -> None:
    """docs/formats.md has a table row for every key a scenario file may hold."""
    from companion.sim import scenario as sc

    doc = (ROOT / "docs" / "formats.md").read_text()
    schemas = [sc.TOP_SCHEMA, sc.RATES_SCHEMA, sc.VEHICLE_SCHEMA, sc.WIND_SCHEMA,
               sc.NOISE_SCHEMA, sc.TURBULENCE_SCHEMA, sc.GUST_SCHEMA, sc.START_SCHEMA,
               sc.METRICS_SCHEMA, config.GUIDANCE_SCHEMA, config.LQR_SCHEMA, config.L1_SCHEMA,
               config.LINEAR_SCHEMA, config.NPFG_SCHEMA, config.LINE_SCHEMA,
               config.ORBIT_SCHEMA]
    missing = [k for s in schemas for k in s if f"| `{k}` |" not in doc]
    assert not missing
