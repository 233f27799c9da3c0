# The designed-experiment analysis. A checkpoint: its top-k predictions decide which validation cells
# the rest of the DAG asks for (see validate.smk).
checkpoint analyze:
    input:
        cells=rules.collect_cells.output.cells,
        design=rules.design.output.design,
        cfg=CFG,
    output:
        model=report(
            P(L.MODEL),
            caption="../report/model.rst",
            category="Analysis",
            labels={"file": "model.json", "content": "the fitted model and its top sets", "format": "JSON"},
        ),
        tables=ANALYSIS_TABLES,
    log:
        out=P(f"{L.LOGS}/analyze.log"),
        benchmark=P(f"{L.BENCHMARKS}/analyze.tsv"),
    params:
        out=lambda wildcards, output: L.sibling(output.model, L.MODEL, L.ANALYSIS),
        analysis={k: v for k, v in config["analysis"].items() if k != "budgets"},  # budgets: budgets.smk only
        version=ANALYSIS_VERSION,  # a changed analysis re-analyses a finished study (hexpipe.doe)
    threads: 1
    conda:
        ENV
    shell:
        "hexpipe analyze --cells {input.cells} --config {input.cfg} --out {params.out}"
        " --benchmark {log.benchmark} > {log.out} 2>&1"
