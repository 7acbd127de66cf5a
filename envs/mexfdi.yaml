# Conda environment for `snakemake --sdm conda`; mirrors pyproject.toml (same lower bounds).
name: mexfdi
channels:
  - conda-forge
  - nodefaults
dependencies:
  - python>=3.11
  - numpy>=2.4
  - scipy>=1.17
  - numba>=0.68
  - python-control>=0.10.2
  - snakemake-minimal>=9.27
  - pyarrow>=26.0
  - matplotlib-base>=3.11
  - pyyaml>=6.0
  - jsonschema>=4.26
  - pip
  - pip:
      - mcap>=1.6
      - rerun-sdk~=0.41.0
      # the project itself, from the repository root
      - -e ..
