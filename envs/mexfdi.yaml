# Conda environment of every rule (`snakemake --sdm conda`): the dependencies of pyproject.toml,
# each pinned to its version in requirements.lock (tests/test_lock.py checks it). Not the project
# itself: the jobs import the library of the workflow's tree (workflow/rules/common.smk puts it
# on PYTHONPATH). The default study's checksums are reproduced by the pip install of the lock
# (hash-checked PyPI wheels), not by this environment: conda-forge builds numpy and scipy
# against other BLAS builds, so the same versions may round differently.
name: mexfdi
channels:
  - conda-forge
  - nodefaults
dependencies:
  - python=3.11
  - numpy==2.4.6
  - scipy==1.17.1
  - numba==0.68.1
  - python-control==0.10.2
  - snakemake-minimal==9.27.2
  - pyarrow==27.0.0
  - matplotlib-base==3.11.2
  - pyyaml==6.0.5
  - jsonschema==4.26.0
  - pip
  - pip:
      - mcap==1.6.0
      - rerun-sdk==0.41.0
