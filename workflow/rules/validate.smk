# Validation (SPEC §7 item 7): train the top-k predicted sets; a set that is already a design run
# reuses its cells, because cells are keyed by observation set, not by run number.


def validation_sets(wildcards=None):
    model = json.loads(open(checkpoints.analyze.get().output.model).read())
    return [L.set_dirname(o) for o in model["top_k"]]


rule collect_validation:
    input:
        meta=lambda wc: cell_files(validation_sets(), L.CELL_META),
        episodes=lambda wc: cell_files(validation_sets(), L.CELL_EPISODES),
        paths=lambda wc: cell_files(validation_sets(), L.CELL_PATHS),
    output:
        P(L.VALIDATION_CELLS),
    log:
        P(f"{L.LOGS}/collect_validation.log"),
    benchmark:
        P(f"{L.BENCHMARKS}/collect_validation.tsv"),
    params:
        sets=lambda wc: ",".join(validation_sets()),
        replicants=REPLICANTS,
    threads: 1
    shell:
        "hexpipe collect --root {CELLS} --sets {params.sets} --replicants {params.replicants}"
        " --out {output} > {log} 2>&1"


rule validate:
    input:
        cells=P(L.CELLS_TABLE),
        validation=P(L.VALIDATION_CELLS),
        model=P(L.MODEL),
        predictions=P(L.analysis_table("predictions")),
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
        " --out {output} > {log} 2>&1"


# Path following (thesis §5.5) with the best validated agent.
rule follow:
    input:
        validation=P(L.VALIDATION_CELLS),
        agents=lambda wc: cell_files(validation_sets(), L.CELL_AGENT),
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
    threads: 1
    shell:
        "hexpipe follow --best-of {input.validation} --root {CELLS} --out {params.out} > {log} 2>&1"
