# CPU image of nidtools. Build, then run with the current folder mounted at /data:
#   docker build -t nidtools .
#   docker run --rm -v "$PWD:/data" --user "$(id -u):$(id -g)" nidtools demo /data/out
# The container starts in /data, so relative paths land in the mounted folder too
# (`... nidtools slam run/frames.h5 -o run/`). It runs as an unprivileged user; with
# --user, the files it writes belong to you, with your umask's modes.
FROM python:3.11-slim

ENV PIP_NO_CACHE_DIR=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    # Caches of matplotlib and torch, writable by any --user (there may be no home).
    MPLCONFIGDIR=/tmp/nid-matplotlib \
    XDG_CACHE_HOME=/tmp/nid-cache
WORKDIR /opt/nidtools

# The CPU wheel of the pinned torch first, so that `pip install .` finds it
# satisfied instead of pulling the multi-GB CUDA build from PyPI.
RUN pip install --index-url https://download.pytorch.org/whl/cpu torch==2.13.0

COPY pyproject.toml README.md ./
COPY nidtools ./nidtools
COPY cli ./cli
COPY configs ./configs
RUN pip install . && rm -rf /opt/nidtools/build

# An unprivileged default user (docker run --user overrides it with yours).
RUN useradd --create-home --uid 1000 --shell /usr/sbin/nologin nid \
    && mkdir /data && chown nid:nid /data
USER nid
WORKDIR /data
VOLUME ["/data"]
ENTRYPOINT ["nid"]
CMD ["--help"]
