# The designed-experiment analysis. A checkpoint: its top-k predictions decide which validation cells
# the rest of the DAG asks for (see validate.smk).
checkpoint analyze:
    input:
        cells=P(L.CELLS_TABLE),
        design=P(L.DESIGN),
        cfg=CFG,
    output:
        model=report(P(L.MODEL), category="Analysis"),
        tables=ANALYSIS_TABLES,
    log:
        P(f"{L.LOGS}/analyze.log"),
    benchmark:
        P(f"{L.BENCHMARKS}/analyze.tsv"),
    params:
        out=P(L.ANALYSIS),
        analysis={k: v for k, v in config["analysis"].items() if k != "budgets"},  # budgets: budgets.smk only
    threads: 1
    shell:
        "hexpipe analyze --cells {input.cells} --config {input.cfg} --out {params.out} > {log} 2>&1"
