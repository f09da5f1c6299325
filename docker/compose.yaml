# One deformd replica with its data directory on a named volume.
#   docker compose -f docker/compose.yaml up --build
services:
  deformd:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: deformd:latest
    ports:
      - "8080:8080"
    environment:
      DEFORMD_LOG: info
      # DEFORMD_AUTH_TOKENS: "change-me"
    volumes:
      - deformd-data:/data
    restart: unless-stopped
    stop_grace_period: 30s
volumes:
  deformd-data: {}
