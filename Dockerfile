# One image for every cosim service; the command picks the participant (see compose.yaml).
ARG PYTHON_IMAGE=python:3.11-slim
FROM ${PYTHON_IMAGE}
# gcc builds the project's FMU from source (cosim fmu build)
RUN apt-get update && apt-get install -y --no-install-recommends gcc libc6-dev \
    && rm -rf /var/lib/apt/lists/*
ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 MPLBACKEND=Agg
WORKDIR /opt/cosim
COPY pyproject.toml README.md ./
COPY messages ./messages
COPY orchestrator ./orchestrator
COPY services ./services
COPY experiments ./experiments
COPY plant_fmu ./plant_fmu
# Editable: the motor FMU is compiled from plant_fmu/ in the source tree on first use.
RUN pip install -e . && cosim fmu build
ENTRYPOINT ["cosim"]
CMD ["--help"]
