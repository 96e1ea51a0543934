# rollrace image: the controller and CLI (the server and PostgreSQL compose file come with issue 4).
FROM python:3.11-slim
RUN apt-get update && apt-get install -y --no-install-recommends gcc make && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY pyproject.toml README.md ./
COPY controller controller
COPY server server
COPY webui webui
COPY tracks tracks
RUN pip install --no-cache-dir .
CMD ["rollrace", "demo"]
