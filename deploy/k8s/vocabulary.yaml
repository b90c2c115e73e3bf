# Stateless vocabulary replicas: every one serves the same vocabulary file
# (baked into the image, or mounted), holds no database and trains nothing.
# Memory: the served tree (the default k=10 L=4 one is a few MiB; a k=10 L=6
# tree of 10^6 words about 40 MiB) plus the messages in flight (--max-message-mb
# each, 64 MiB by default), which gRPC's quota bounds: --max-transport-memory-mb
# 256 keeps them, with their parsed copies, within about 450 MiB of the 1 GiB
# limit (the server's default, 1024, is for a machine of its own).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: hbrb-vocabulary
spec:
  replicas: 3
  selector:
    matchLabels:
      app.kubernetes.io/name: hbrb
      app.kubernetes.io/component: vocabulary
  template:
    metadata:
      labels:
        app.kubernetes.io/name: hbrb
        app.kubernetes.io/component: vocabulary
    spec:
      containers:
        - name: hbrb-server
          image: hbrb:0.1.0
          args:
            - --vocab=/usr/local/share/hbrb/default_vocab.hbrb
            - --listen=0.0.0.0:50051
            - --no-training
            - --max-transport-memory-mb=256
            - --metrics-listen=0.0.0.0:9464
          ports:
            - name: grpc
              containerPort: 50051
            - name: metrics
              containerPort: 9464
          readinessProbe:
            grpc:
              port: 50051
            periodSeconds: 5
          livenessProbe:
            grpc:
              port: 50051
            periodSeconds: 10
            failureThreshold: 3
          startupProbe:
            grpc:
              port: 50051
            periodSeconds: 2
            failureThreshold: 60
          resources:
            requests:
              cpu: "1"
              memory: 512Mi
            limits:
              memory: 1Gi
---
apiVersion: v1
kind: Service
metadata:
  name: hbrb-vocabulary
spec:
  selector:
    app.kubernetes.io/name: hbrb
    app.kubernetes.io/component: vocabulary
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      appProtocol: kubernetes.io/h2c
