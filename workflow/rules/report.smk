rule report:
    input:
        manifest=f"{R}/figures/figures.json",
        validation=f"{R}/tables/validation.parquet",
        model=f"{R}/analysis/model.json",
    output:
        report(f"{R}/report.html", category="Report"),
    log:
        f"{R}/logs/report.log",
    benchmark:
        f"{R}/benchmarks/report.tsv",
    params:
        cfg=CFG,
    threads: 1
    shell:
        "hexpipe report --results {R} --config {params.cfg} --out {output} > {log} 2>&1"
