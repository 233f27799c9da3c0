# hexpipe on one machine:  snakemake --profile profiles/local -- report
# (the same as `snakemake -j2 report` plus the resume-friendly flags; see docs/cluster.md)
cores: 2                      # raise to the machine's core count; every rule uses one
rerun-incomplete: true        # a cell killed mid-run is retrained (it resumes from its checkpoint)
keep-going: true              # a failed cell does not stop the others; rerun to retry it
printshellcmds: true
