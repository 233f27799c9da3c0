# Validation (SPEC §7 item 7): train the top-k predicted sets; a set that is already a design run
# reuses its cells, because cells are keyed by observation set, not by run number.


def validation_sets(wildcards=None):
    model = json.loads(open(checkpoints.analyze.get().output.model).read())
    return [cell_dirname(o) for o in model["top_k"]]


rule collect_validation:
    input:
        meta=lambda wc: cell_files(validation_sets(), "cell.json"),
        paths=lambda wc: cell_files(validation_sets(), "paths.parquet"),
    output:
        f"{R}/tables/validation_cells.parquet",
    log:
        f"{R}/logs/collect_validation.log",
    benchmark:
        f"{R}/benchmarks/collect_validation.tsv",
    params:
        sets=lambda wc: ",".join(validation_sets()),
        replicants=REPLICANTS,
    threads: 1
    shell:
        "hexpipe cells --root {CELLS} --sets {params.sets} --replicants {params.replicants}"
        " --out {output} > {log} 2>&1"


rule validate:
    input:
        cells=f"{R}/tables/cells.parquet",
        validation=f"{R}/tables/validation_cells.parquet",
        model=f"{R}/analysis/model.json",
    output:
        report(f"{R}/tables/validation.parquet", category="Validation"),
    log:
        f"{R}/logs/validate.log",
    benchmark:
        f"{R}/benchmarks/validate.tsv",
    params:
        analysis=f"{R}/analysis",
    threads: 1
    shell:
        "hexpipe validate --cells {input.cells} --validation {input.validation} --analysis {params.analysis}"
        " --out {output} > {log} 2>&1"


# Path following (thesis §5.5) with the best validated agent.
rule follow:
    input:
        validation=f"{R}/tables/validation_cells.parquet",
        agents=lambda wc: cell_files(validation_sets(), "agent.pt"),
    output:
        paths=f"{R}/follow/follow.parquet",
        goals=f"{R}/follow/goals.parquet",
    log:
        f"{R}/logs/follow.log",
    benchmark:
        f"{R}/benchmarks/follow.tsv",
    params:
        out=f"{R}/follow",
    threads: 1
    shell:
        "hexpipe follow --best-of {input.validation} --root {CELLS} --out {params.out} > {log} 2>&1"
