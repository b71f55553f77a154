# Snakemake picks this profile up by itself when run from the repository root
# (a workflow profile): settings for a run on this machine.
cores: all
printshellcmds: true
rerun-incomplete: true
keep-going: true
