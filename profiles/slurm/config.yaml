# Run the workflow on a SLURM cluster, one sbatch job per rule instance:
#   pip install '.[workflow]'          # snakemake + snakemake-executor-plugin-slurm
#   snakemake --profile profiles/slurm --configfile my-benchmark.yaml
# Edit slurm_partition (and slurm_account, where your cluster needs one). Each job asks
# for the rule's threads as --cpus-per-task, its resources.mem_mb as --mem and its
# resources.runtime (minutes, from config.yaml's runtime_min) as --time; nid's
# --threads gets the same number, so a job never uses more CPUs than it was given.
executor: slurm
jobs: 100
latency-wait: 60
rerun-incomplete: true
keep-going: true
printshellcmds: true
retries: 1
default-resources:
  slurm_partition: "cpu"
  # slurm_account: "my-account"
  mem_mb: 2000
  runtime: 60
