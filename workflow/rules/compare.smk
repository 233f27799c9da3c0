# Scenarios side by side (issue 17): `snakemake -j2 compare` compares every scenario of this preset whose
# study has finished (its validation table exists); run a scenario's study first with --config scenario=NAME.
SCENARIO_NAMES = ["flat", *sorted(config.get("scenarios") or {})]
# a study counts once its validation is collected: its model and its top sets' cells exist
COMPARED = {s: L.root(PRESET, s) for s in SCENARIO_NAMES if os.path.exists(f"{L.root(PRESET, s)}/{L.VALIDATION}")}
ROBUSTNESS = f"{L.compare_root(PRESET)}/{L.ROBUSTNESS}"
ROBUSTNESS_FILE = f"{ROBUSTNESS}/{L.ROBUSTNESS_IN}"  # one agent's test paths in one scenario


@functools.lru_cache(maxsize=None)
def study_validation_cells(results_dir):
    """A finished study's validation cells: (set, replicant) -> cell directory (read once per study)."""
    return validation_cells_of(results_dir)


def robustness_paths(wildcards=None):
    """Every validation cell of each compared study's top sets (its tables/validation_cells.parquet), run
    on the test paths in every scenario (an error naming what is missing when fewer than two studies have
    finished)."""
    if len(COMPARED) < 2:
        raise ValueError(
            f"compare needs two finished studies of preset {PRESET}, found {sorted(COMPARED) or 'none'}: "
            "run one first with `make report SCENARIO=name`"
        )
    return [
        ROBUSTNESS_FILE.format(trained=s, obs=o, rep=k, scenario=t)
        for s, d in COMPARED.items()
        for (o, k) in study_validation_cells(d)
        for t in SCENARIO_NAMES
    ]


def trained_cell(wc):
    """The study's validation cell (issue 25: under validation/ when it validated fresh, else cells/)."""
    d = L.root(PRESET, wc.trained)
    return f"{d}/{study_validation_cells(d)[(wc.obs, int(wc.rep))]}"


# A trained agent in another scenario (robustness): the top sets' cells are the studies' validation cells.
rule robustness_paths:
    input:
        meta=lambda wc: f"{trained_cell(wc)}/{L.CELL_META}",
        agent=lambda wc: f"{trained_cell(wc)}/{L.CELL_AGENT}",
    output:
        ROBUSTNESS_FILE,
    wildcard_constraints:
        trained="[a-z][a-z0-9_]*",
        scenario="[a-z][a-z0-9_]*",
    log:
        f"{L.compare_root(PRESET)}/logs/robustness/{{trained}}/{{obs}}_rep{{rep}}_in-{{scenario}}.log",
    benchmark:
        f"{L.compare_root(PRESET)}/benchmarks/robustness/{{trained}}/{{obs}}_rep{{rep}}_in-{{scenario}}.tsv",
    params:
        cfg=CFG,
        cell=trained_cell,
        seconds=BUDGET.get("test_seconds", config["test_paths"]["seconds"]),
    threads: 1
    shell:
        "hexpipe evaluate --cell {params.cell} --config {params.cfg} --scenario {wildcards.scenario}"
        " --seconds {params.seconds} --out {output} > {log} 2>&1"


rule compare:
    input:
        models=[f"{d}/{L.MODEL}" for d in COMPARED.values()],
        cells=[f"{d}/{L.CELLS_TABLE}" for d in COMPARED.values()],
        terms=[f"{d}/{L.analysis_table('terms_reduced')}" for d in COMPARED.values()],
        cfgs=[f"{d}/{L.CONFIG}" for d in COMPARED.values()],  # each directory's scenario name
        robustness=robustness_paths,
    output:
        f"{L.compare_root(PRESET)}/compare.html",
    log:
        f"{L.compare_root(PRESET)}/compare.log",
    params:
        dirs=" ".join(COMPARED.values()),
        out=L.compare_root(PRESET),
        robustness=ROBUSTNESS,
    threads: 1
    shell:
        "hexpipe compare --results {params.dirs} --out {params.out} --robustness {params.robustness}"
        " > {log} 2>&1"
