# rollrace image: the server (and the CLI). Build from the repository root:
#   docker build -f docker/Dockerfile -t rollrace .
# Alone it serves on its embedded SQLite in /app/data; docker/compose.yaml adds PostgreSQL.
FROM python:3.11-slim
RUN apt-get update && apt-get install -y --no-install-recommends gcc make && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY pyproject.toml README.md ./
COPY controller controller
COPY server server
COPY webui webui
COPY rollrace rollrace
COPY tracks tracks
# torch==2.13.0 from PyTorch's CPU index: PyPI's build of the same version carries CUDA (GBs).
RUN pip install --no-cache-dir --extra-index-url https://download.pytorch.org/whl/cpu .
ENV ROLLRACE_HOST=0.0.0.0
EXPOSE 8000
CMD ["rollrace", "serve"]
