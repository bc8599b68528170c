# One image for every cosim service; the command picks the participant (see compose.yaml).
ARG PYTHON_IMAGE=python:3.11-slim
FROM ${PYTHON_IMAGE}
ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 MPLBACKEND=Agg
WORKDIR /opt/cosim
COPY pyproject.toml README.md ./
COPY messages ./messages
COPY orchestrator ./orchestrator
COPY services ./services
COPY experiments ./experiments
RUN pip install .
ENTRYPOINT ["cosim"]
CMD ["--help"]
