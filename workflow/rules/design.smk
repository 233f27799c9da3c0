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
        # the design's settings: changing the generators, runs, model order or fold rewrites the design
        # (and so everything downstream); the effective config file is a param, not an input, by design
        design=json.dumps(config["design"], sort_keys=True),
    threads: 1
    shell:
        "hexpipe design --config {params.cfg} --out {params.out} > {log} 2>&1"
