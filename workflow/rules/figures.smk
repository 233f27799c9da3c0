# Every figure of the report, from the tables of the stages before (hexpipe.report.figures reads exactly these).
rule figures:
    input:
        cfg=CFG,
        design=P(L.DESIGN),
        cells=P(L.CELLS_TABLE),
        curves=P(L.CURVES_TABLE),
        paths=P(L.PATHS_TABLE),
        model=P(L.MODEL),
        analysis=ANALYSIS_TABLES,
        budgets=BUDGET_TABLES,
        validation=P(L.VALIDATION),
        follow=P(L.FOLLOW_PATHS),
        goals=P(L.FOLLOW_GOALS),
    output:
        manifest=P(L.MANIFEST),
    log:
        P(f"{L.LOGS}/figures.log"),
    benchmark:
        P(f"{L.BENCHMARKS}/figures.tsv"),
    params:
        out=lambda wildcards, output: L.sibling(output.manifest, L.MANIFEST, L.FIGURES),
        results=lambda wildcards, input: L.root_of(input.cfg, L.CONFIG),
    threads: 1
    conda:
        ENV
    shell:
        "hexpipe figures --results {params.results} --config {input.cfg} --out {params.out} > {log} 2>&1"
