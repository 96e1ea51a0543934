# The server on PostgreSQL:  ROLLRACE_OPERATOR_TOKEN=... docker compose -f docker/compose.yaml up
# Dashboard on http://localhost:8000 (the live view is relayed under /viser/ on the same port).
services:
  db:
    image: postgres:16
    environment:
      POSTGRES_USER: rollrace
      POSTGRES_PASSWORD: rollrace
      POSTGRES_DB: rollrace
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U rollrace -d rollrace"]
      interval: 2s
      retries: 30
  server:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    environment:
      DATABASE_URL: postgresql+psycopg://rollrace:rollrace@db:5432/rollrace
      ROLLRACE_OPERATOR_TOKEN: ${ROLLRACE_OPERATOR_TOKEN:?set ROLLRACE_OPERATOR_TOKEN for Start, Stop and E-stop}
    ports:
      - "8000:8000"
    volumes:
      - rundata:/app/data
    depends_on:
      db:
        condition: service_healthy
volumes:
  pgdata:
  rundata:
