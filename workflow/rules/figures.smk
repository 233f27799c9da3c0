rule figures:
    input:
        design=f"{R}/design/design.parquet",
        cells=f"{R}/tables/cells.parquet",
        curves=f"{R}/tables/curves.parquet",
        paths=f"{R}/tables/paths.parquet",
        model=f"{R}/analysis/model.json",
        validation=f"{R}/tables/validation.parquet",
        follow=f"{R}/follow/follow.parquet",
    output:
        manifest=f"{R}/figures/figures.json",
    log:
        f"{R}/logs/figures.log",
    benchmark:
        f"{R}/benchmarks/figures.tsv",
    params:
        cfg=CFG,
    threads: 1
    shell:
        "hexpipe figures --results {R} --config {params.cfg} --out {R}/figures > {log} 2>&1"
