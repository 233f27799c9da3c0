# Validation (SPEC §7 item 7, issue 25). validation.mode fresh (the default): every top-k set trains
# fresh replicants from the validation seed stream under R/validation/, so no prediction is scored from
# the cells it was fitted to; their number (validation.replicants, `auto` = sized by the shortfall
# test's power on the study's own variance) is read after the analysis checkpoint. validation.mode
# reuse (the thesis's protocol, the thesis preset): the design's cells R/cells/, so a top set that is a
# design run reuses its cells (cells are keyed by observation set, not by run number).
FRESH = VALIDATION_CFG.mode == "fresh"
VALIDATION_CELL = VCELL if FRESH else CELL
VALIDATION_ROOT = P(L.cells_root("validation" if FRESH else "design"))


def validation_sets(wildcards=None):
    model = json.loads(open(checkpoints.analyze.get().output.model).read())
    return [L.set_dirname(o) for o in model["top_k"]]


def validation_replicants(wildcards=None):
    """Validation replicants per top set (hexpipe.doe.validation.validation_replicants), after the analysis."""
    checkpoints.analyze.get()
    return plan_validation(config, P(L.ANALYSIS))


def validation_files(name):
    return lambda wc: cell_files(validation_sets(), name, validation_replicants(), VALIDATION_CELL)


# A validation cell: as train_cell, from the validation seed stream (its fingerprint names the stream).
rule train_validation_cell:
    output:
        meta=f"{VCELL}/{L.CELL_META}",
        episodes=f"{VCELL}/{L.CELL_EPISODES}",
        agent=f"{VCELL}/{L.CELL_AGENT}",
    log:
        P(f"{L.LOGS}/train_validation/{{obs}}_rep{{rep}}.log"),
    benchmark:
        P(f"{L.BENCHMARKS}/train_validation/{{obs}}_rep{{rep}}.tsv"),
    params:
        cfg=CFG,
        preset=PRESET,
        out=lambda wc: VCELL.format(obs=wc.obs, rep=wc.rep),
        train=lambda wc: train_params(wc, "validation"),
    threads: 1
    priority: 1  # as train_cell (issue 27)
    resources:
        runtime=lambda wc: {"smoke": 10, "demo": 30}.get(PRESET, 720),
        mem_mb=lambda wc: 2000 if PRESET != "thesis" else 12000,
    shell:
        "hexpipe train --observations {wildcards.obs} --replicant {wildcards.rep} --preset {params.preset}"
        " --stream validation --config {params.cfg} --threads {threads} --out {params.out} > {log} 2>&1"


rule evaluate_validation_cell:
    input:
        meta=f"{VCELL}/{L.CELL_META}",
        agent=f"{VCELL}/{L.CELL_AGENT}",
    output:
        f"{VCELL}/{L.CELL_PATHS}",
    log:
        P(f"{L.LOGS}/evaluate_validation/{{obs}}_rep{{rep}}.log"),
    benchmark:
        P(f"{L.BENCHMARKS}/evaluate_validation/{{obs}}_rep{{rep}}.tsv"),
    params:
        cfg=CFG,
        cell=lambda wc: VCELL.format(obs=wc.obs, rep=wc.rep),
        test_paths=config["test_paths"],
        seconds=BUDGET.get("test_seconds", config["test_paths"]["seconds"]),
    threads: 1
    shell:
        "hexpipe evaluate --cell {params.cell} --config {params.cfg} --seconds {params.seconds}"
        " --out {output} > {log} 2>&1"


rule collect_validation:
    input:
        meta=validation_files(L.CELL_META),
        episodes=validation_files(L.CELL_EPISODES),
        paths=validation_files(L.CELL_PATHS),
    output:
        P(L.VALIDATION_CELLS),
    log:
        P(f"{L.LOGS}/collect_validation.log"),
    benchmark:
        P(f"{L.BENCHMARKS}/collect_validation.tsv"),
    params:
        root=VALIDATION_ROOT,
        sets=lambda wc: ",".join(validation_sets()),
        replicants=validation_replicants,
    threads: 1
    shell:
        "hexpipe collect --root {params.root} --sets {params.sets} --replicants {params.replicants}"
        " --out {output} > {log} 2>&1"


rule validate:
    input:
        cells=P(L.CELLS_TABLE),
        validation=P(L.VALIDATION_CELLS),
        model=P(L.MODEL),
        predictions=P(L.analysis_table("predictions")),
        cfg=CFG,
    output:
        report(P(L.VALIDATION), category="Validation"),
    log:
        P(f"{L.LOGS}/validate.log"),
    benchmark:
        P(f"{L.BENCHMARKS}/validate.tsv"),
    params:
        analysis=P(L.ANALYSIS),
    threads: 1
    shell:
        "hexpipe validate --cells {input.cells} --validation {input.validation} --analysis {params.analysis}"
        " --config {input.cfg} --out {output} > {log} 2>&1"


# Path following (thesis §5.5) with the best validation agent.
rule follow:
    input:
        validation=P(L.VALIDATION_CELLS),
        agents=validation_files(L.CELL_AGENT),
    output:
        paths=P(L.FOLLOW_PATHS),
        goals=P(L.FOLLOW_GOALS),
        meta=P(L.FOLLOW_META),
    log:
        P(f"{L.LOGS}/follow.log"),
    benchmark:
        P(f"{L.BENCHMARKS}/follow.tsv"),
    params:
        out=P(L.FOLLOW),
        root=VALIDATION_ROOT,
    threads: 1
    shell:
        "hexpipe follow --best-of {input.validation} --root {params.root} --out {params.out} > {log} 2>&1"
