# CPU image of nidtools: `docker build -t nidtools . && docker run --rm -v $PWD/data:/data nidtools --help`
FROM python:3.11-slim

ENV PIP_NO_CACHE_DIR=1 PYTHONDONTWRITEBYTECODE=1
WORKDIR /opt/nidtools

# The CPU wheel of the pinned torch first, so that `pip install .` finds it
# satisfied instead of pulling the multi-GB CUDA build from PyPI.
RUN pip install --index-url https://download.pytorch.org/whl/cpu torch==2.13.0

COPY pyproject.toml README.md ./
COPY nidtools ./nidtools
COPY cli ./cli
COPY configs ./configs
RUN pip install .

WORKDIR /work
ENTRYPOINT ["nid"]
CMD ["--help"]
