# Configuration, validation and the names every rule shares.
import functools
import json
import os

import yaml
from snakemake.utils import validate

from hexpipe import results as L
from hexpipe.config import fill_defaults, preset as preset_budget, validate_config
from hexpipe.doe.design import design_from_config
from hexpipe.doe.validation import Settings as ValidationSettings, validation_cells_of, validation_replicants as plan_validation
from hexpipe.atomic import write_text
from hexpipe.rl.hyperparameters import training_params

validate(config, "../schemas/design.schema.yaml")  # a typo fails here, with the key named
validate_config(config, source="config (with --config overrides)")
fill_defaults(config)  # the training keys the config is silent on, from hexpipe/rl/hyperparameters.py

PRESET = config["preset"]
SCENARIO = config.get("scenario") or "flat"
BUDGET = preset_budget(config)
REPLICANTS = BUDGET["replicants"]
R = L.root(PRESET, SCENARIO)  # every path below comes from hexpipe/results.py, the one owner of the layout


def P(rel):
    """A path of the results layout (hexpipe.results) under this preset's results directory."""
    return f"{R}/{rel}"


CELLS = P(L.CELLS)

# The effective configuration (config/design.yaml plus --config overrides) is what every stage reads;
# it is rewritten only when its content changes, so an unchanged rerun touches nothing.
CFG = P(L.CONFIG)
_cfg_text = yaml.safe_dump(dict(config), sort_keys=True)
if not os.path.exists(CFG) or open(CFG).read() != _cfg_text:
    write_text(_cfg_text, CFG)

DESIGN = design_from_config(config["design"]).table()
DESIGN_SETS = [L.set_dirname(o) for o in DESIGN["observations"]]


def train_params(wildcards, stream="design"):
    """The cell's fingerprint (hexpipe.rl.hyperparameters.Hyperparameters.fingerprint): every setting that changes what
    the cell trains, the behaviour version included, and nothing else. Changing one retrains exactly the
    cells it changes; changing an analysis setting retrains nothing. A validation cell's includes its
    stream; a design cell's does not (design cells keep the fingerprint they had before issue 25)."""
    obs = "" if wildcards.obs == "none" else wildcards.obs
    return training_params(config, obs, int(wildcards.rep), stream=stream)


wildcard_constraints:
    obs="[A-G]+|none",
    rep=r"\d+",


# a cell's directory, with Snakemake wildcards {obs} (the set's directory name) and {rep}
CELL = P(L.CELL)
# a validation cell's (issue 25): fresh replicants of a top set from the validation seed stream
VCELL = P(L.VALIDATION_CELL)
VALIDATION_CFG = ValidationSettings.from_config(config)  # validation: with the preset's override; errors at start


def cell_files(sets, name, replicants=None, cell=None):
    """File ``name`` of every replicant of each set (directory names, as DESIGN_SETS); ``cell`` = CELL
    (default) or VCELL, ``replicants`` default REPLICANTS."""
    cell = cell or CELL
    return [f"{cell.format(obs=o, rep=k)}/{name}" for o in sets for k in range(replicants or REPLICANTS)]

ANALYSIS_TABLES = [P(t) for t in L.analysis_tables(config["analysis"].get("transform", "exp"))]
