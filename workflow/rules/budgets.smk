# The anytime analysis (issue 25): the study re-analysed at several training budgets (analysis.budgets) from
# its own learning curves; a cell's first e episodes are a cell trained for e episodes, so nothing retrains.
BUDGET_TABLES = [P(t) for t in L.budget_tables()]


rule budgets:
    input:
        cells=P(L.CELLS_TABLE),
        curves=P(L.CURVES_TABLE),
        design=P(L.DESIGN),
        cfg=CFG,
    output:
        tables=BUDGET_TABLES,
    log:
        P(f"{L.LOGS}/budgets.log"),
    benchmark:
        P(f"{L.BENCHMARKS}/budgets.tsv"),
    params:
        out=P(L.BUDGETS),
        analysis=config["analysis"],
    threads: 1
    shell:
        "hexpipe budgets --cells {input.cells} --curves {input.curves} --config {input.cfg} --out {params.out} > {log} 2>&1"
