# docker compose -f docker/compose.yaml up --build
services:
  hbrb:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: hbrb
    ports:
      - "127.0.0.1:50051:50051"
    volumes:
      - hbrb-data:/var/lib/hbrb
    # To serve your own vocabulary, mount it and pass it:
    #   volumes: ["./ORBvoc.bin:/vocab/ORBvoc.bin:ro", "hbrb-data:/var/lib/hbrb"]
    #   command: ["--vocab", "/vocab/ORBvoc.bin", "--listen", "0.0.0.0:50051",
    #             "--data-dir", "/var/lib/hbrb"]
    # On TLS (add "--tls-cert", "/certs/server.pem", "--tls-key", "/certs/server.key" to the
    # command and mount ./certs:/certs:ro), the image's health check needs the CA:
    #   environment:
    #     HBRB_TLS_CA: /certs/server.pem
    #     HBRB_TLS_SERVER_NAME: hbrb.example.org
    stop_signal: SIGTERM
    stop_grace_period: 15s
    restart: unless-stopped

volumes:
  hbrb-data:
