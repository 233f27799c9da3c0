# The designed-experiment analysis. A checkpoint: its top-k predictions decide which validation cells
# the rest of the DAG asks for (see validate.smk).
checkpoint analyze:
    input:
        cells=f"{R}/tables/cells.parquet",
        design=f"{R}/design/design.parquet",
    output:
        model=report(f"{R}/analysis/model.json", category="Analysis"),
        predictions=f"{R}/analysis/predictions.parquet",
    log:
        f"{R}/logs/analyze.log",
    benchmark:
        f"{R}/benchmarks/analyze.tsv",
    params:
        cfg=CFG,
        out=f"{R}/analysis",
        analysis=config["analysis"],
    threads: 1
    shell:
        "hexpipe analyze --cells {input.cells} --config {params.cfg} --out {params.out} > {log} 2>&1"
