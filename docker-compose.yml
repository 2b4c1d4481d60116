# CareWatch on PostgreSQL: API (several uvicorn workers + dashboard), any number
# of analysis workers (docker compose up --scale worker=4), and a gateway for a
# radio base station on a serial port. See docs/deployment.md.
name: carewatch

x-carewatch: &carewatch
  build: .
  image: carewatch:latest
  restart: unless-stopped
  environment: &environment
    DATABASE_URL: postgresql://carewatch:${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in .env}@db:5432/carewatch
    CAREWATCH_SECRET_KEY: ${CAREWATCH_SECRET_KEY:?set CAREWATCH_SECRET_KEY in .env}
    CAREWATCH_WEBHOOK_DASHBOARD_URL: ${CAREWATCH_WEBHOOK_DASHBOARD_URL:-http://localhost:8000}
    # the one mail relay of relatives' e-mail (unset host: no e-mail); the password stays in .env
    CAREWATCH_MAIL_HOST: ${CAREWATCH_MAIL_HOST:-}
    CAREWATCH_MAIL_SECURITY: ${CAREWATCH_MAIL_SECURITY:-starttls}
    CAREWATCH_MAIL_USERNAME: ${CAREWATCH_MAIL_USERNAME:-}
    CAREWATCH_MAIL_PASSWORD: ${CAREWATCH_MAIL_PASSWORD:-}
    CAREWATCH_MAIL_FROM_ADDRESS: ${CAREWATCH_MAIL_FROM_ADDRESS:-carewatch@localhost}
  depends_on:
    db:
      condition: service_healthy

services:
  db:
    image: postgres:16
    restart: unless-stopped
    environment:
      POSTGRES_USER: carewatch
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in .env}
      POSTGRES_DB: carewatch
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U carewatch -d carewatch"]
      interval: 5s
      timeout: 5s
      retries: 10

  api:
    <<: *carewatch
    command: ["carewatch", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "4"]
    environment:
      <<: *environment
      # Docker's default seccomp profile refuses the user namespaces of Chromium's sandbox: true needs a
      # profile that allows them (security_opt: [seccomp=...], docs/deployment.md "Report PDFs")
      CAREWATCH_API_CHROMIUM_SANDBOX: ${CAREWATCH_API_CHROMIUM_SANDBOX:-false}
    ports:
      - "8000:8000"
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request,sys; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/readyz', timeout=4).status == 200 else 1)"]
      interval: 15s
      timeout: 5s
      retries: 5

  worker:
    <<: *carewatch
    command: ["carewatch", "worker"]
    depends_on:
      api:
        condition: service_healthy
    healthcheck:
      disable: true

  gateway:
    <<: *carewatch
    command: ["carewatch", "gateway", "--serial", "/dev/carewatch-radio", "--server", "http://api:8000", "--device-key", "${CAREWATCH_GATEWAY_KEY:?create a key with carewatch apikey create}", "--spool", "/data/spool"]
    devices:
      - "${CAREWATCH_SERIAL_DEVICE:-/dev/ttyUSB0}:/dev/carewatch-radio"
    volumes:
      - gateway-spool:/data
    depends_on:
      api:
        condition: service_healthy
    healthcheck:
      disable: true

volumes:
  pgdata:
  gateway-spool:
