# A real Prefect server backed by PostgreSQL (instead of the ephemeral SQLite API).
#
#   docker compose -f deploy/docker-compose.yml up -d
#   export PREFECT_API_URL=http://<this-host>:4200/api      # on every machine that runs flows or workers
#
# Change the password (here and in the URL) before exposing the port beyond a trusted network.
services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: prefect
      POSTGRES_PASSWORD: prefect
      POSTGRES_DB: prefect
    volumes:
      - prefect-db:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U prefect"]
      interval: 5s
      retries: 10

  prefect-server:
    image: prefecthq/prefect:3.9.4-python3.11
    command: prefect server start --host 0.0.0.0 --port 4200
    environment:
      PREFECT_API_DATABASE_CONNECTION_URL: postgresql+asyncpg://prefect:prefect@postgres:5432/prefect
      PREFECT_SERVER_ANALYTICS_ENABLED: "false"
      DO_NOT_TRACK: "1"
      PREFECT_UI_API_URL: http://localhost:4200/api
      # flows.runtime.SERVER_ENV: task-run state events written in batches (a third of the
      # server's CPU per task run; task runs show up to 5 s later)
      PREFECT_SERVER_SERVICES_TASK_RUN_RECORDER_BATCH_SIZE: "200"
      # ... and into the event feed, likewise (events show up to 5 s later)
      PREFECT_SERVER_SERVICES_EVENT_PERSISTER_BATCH_SIZE: "200"
    ports:
      - "4200:4200"
    depends_on:
      postgres:
        condition: service_healthy

volumes:
  prefect-db:
