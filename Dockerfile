# CareWatch service image: API (+ dashboard), worker and gateway all run from it.
FROM python:3.11-slim-bookworm

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    CAREWATCH_DATA_DIR=/data

# Chromium prints the clinical reports to PDF (CAREWATCH_API_CHROMIUM)
RUN apt-get update \
 && apt-get install -y --no-install-recommends chromium \
 && rm -rf /var/lib/apt/lists/*

WORKDIR /app
COPY pyproject.toml README.md alembic.ini ./
COPY backend ./backend
RUN pip install . \
 && useradd --system --uid 10001 --home-dir /data carewatch \
 && mkdir -p /data && chown carewatch /data

USER carewatch
VOLUME ["/data"]
EXPOSE 8000
HEALTHCHECK --interval=15s --timeout=5s --retries=5 \
  CMD python -c "import urllib.request,sys; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4).status == 200 else 1)"
CMD ["carewatch", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "4"]
