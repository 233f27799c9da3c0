# The anytime analysis (issue 25): the study re-analysed at several training budgets (analysis.budgets) from
# its own learning curves; a cell's first e episodes are a cell trained for e episodes, so nothing retrains.
rule budgets:
    input:
        cells=rules.collect_cells.output.cells,
        curves=rules.collect_cells.output.curves,
        design=rules.design.output.design,
        cfg=CFG,
    output:
        tables=BUDGET_TABLES,
    log:
        out=P(f"{L.LOGS}/budgets.log"),
        benchmark=P(f"{L.BENCHMARKS}/budgets.tsv"),
    params:
        out=lambda wildcards, output: L.sibling(output.tables[0], L.budget_tables()[0], L.BUDGETS),
        analysis=config["analysis"],
        version=ANALYSIS_VERSION,  # a changed analysis re-analyses a finished study (hexpipe.doe)
    threads: 1
    conda:
        ENV
    shell:
        "hexpipe budgets --cells {input.cells} --curves {input.curves} --config {input.cfg} --out {params.out}"
        " --benchmark {log.benchmark} > {log.out} 2>&1"
