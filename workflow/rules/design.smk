rule design:
    output:
        design=report(
            P(L.DESIGN),
            caption="../report/design.rst",
            category="Design",
            labels={"file": "design.parquet", "content": "runs in standard order", "format": "Parquet"},
        ),
        aliases=P(L.ALIASES),
    log:
        out=P(f"{L.LOGS}/design.log"),
        benchmark=P(f"{L.BENCHMARKS}/design.tsv"),
    params:
        # unused by the command; kept so that the params a study recorded before issue 29 still match
        # (docs/decisions.md, "Rerun triggers"): an upgrade retrains nothing
        cfg=CFG,
        config=whole_config,
        out=lambda wildcards, output: os.path.dirname(output.design),
        # the design's settings: changing the generators, runs, model order or fold rewrites the design
        # (and so everything downstream); the rest of the config does not
        design=json.dumps(config["design"], sort_keys=True),
    threads: 1
    conda:
        ENV
    shell:
        "hexpipe design --config-json {params.config:q} --out {params.out} --benchmark {log.benchmark} > {log.out} 2>&1"
