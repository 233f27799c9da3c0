rule design:
    output:
        design=report(f"{R}/design/design.parquet", category="Design"),
        aliases=f"{R}/design/aliases.parquet",
    log:
        f"{R}/logs/design.log",
    benchmark:
        f"{R}/benchmarks/design.tsv",
    params:
        cfg=CFG,
        out=f"{R}/design",
    threads: 1
    shell:
        "hexpipe design --config {params.cfg} --out {params.out} > {log} 2>&1"
