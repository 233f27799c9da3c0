rule design:
    output:
        design=report(P(L.DESIGN), category="Design"),
        aliases=P(L.ALIASES),
    log:
        P(f"{L.LOGS}/design.log"),
    benchmark:
        P(f"{L.BENCHMARKS}/design.tsv"),
    params:
        cfg=CFG,
        out=P("design"),
    threads: 1
    shell:
        "hexpipe design --config {params.cfg} --out {params.out} > {log} 2>&1"
