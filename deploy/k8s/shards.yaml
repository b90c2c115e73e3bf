# Database shards: each pod keeps its databases on its own volume. The router
# picks a database's shard by the consistent hash of its name over the shard
# Services below (one stable ClusterIP per shard, so a restarted pod keeps
# its address in the router's configuration).
# Memory: about 33 KB per entry without geometry and 81 KB with 48 KB of
# geometry (README, place_store_bench), plus recovery's peak of about 10%:
# the 10 Gi request fits 100k entries with geometry (--max-entries bounds
# each database), and the 12 Gi limit also the calls in flight (gRPC's quota,
# --max-transport-memory-mb 1024 by default, with their parsed copies).
apiVersion: v1
kind: Service
metadata:
  name: hbrb-shards
spec:
  clusterIP: None  # Headless: the StatefulSet's pod names.
  selector:
    app.kubernetes.io/name: hbrb
    app.kubernetes.io/component: shard
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: hbrb-shard
spec:
  serviceName: hbrb-shards
  replicas: 3
  podManagementPolicy: Parallel
  selector:
    matchLabels:
      app.kubernetes.io/name: hbrb
      app.kubernetes.io/component: shard
  template:
    metadata:
      labels:
        app.kubernetes.io/name: hbrb
        app.kubernetes.io/component: shard
    spec:
      terminationGracePeriodSeconds: 60  # Shutdown compacts every database.
      securityContext:
        fsGroup: 10001  # The image's hbrb user owns the volume.
      containers:
        - name: hbrb-server
          image: hbrb:0.1.0
          args:
            - --vocab=/usr/local/share/hbrb/default_vocab.hbrb
            - --listen=0.0.0.0:50051
            - --data-dir=/var/lib/hbrb
            - --max-entries=100000
            - --metrics-listen=0.0.0.0:9464
          ports:
            - name: grpc
              containerPort: 50051
            - name: metrics
              containerPort: 9464
          volumeMounts:
            - name: data
              mountPath: /var/lib/hbrb
          # Start-up recovers every database (about 25 s for 100k entries).
          startupProbe:
            grpc:
              port: 50051
            periodSeconds: 5
            failureThreshold: 120
          readinessProbe:
            grpc:
              port: 50051
            periodSeconds: 5
          livenessProbe:
            grpc:
              port: 50051
            periodSeconds: 10
            failureThreshold: 3
          resources:
            requests:
              cpu: "1"
              memory: 10Gi
            limits:
              memory: 12Gi
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 20Gi
---
apiVersion: v1
kind: Service
metadata:
  name: hbrb-shard-0
spec:
  selector:
    statefulset.kubernetes.io/pod-name: hbrb-shard-0
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      appProtocol: kubernetes.io/h2c
---
apiVersion: v1
kind: Service
metadata:
  name: hbrb-shard-1
spec:
  selector:
    statefulset.kubernetes.io/pod-name: hbrb-shard-1
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      appProtocol: kubernetes.io/h2c
---
apiVersion: v1
kind: Service
metadata:
  name: hbrb-shard-2
spec:
  selector:
    statefulset.kubernetes.io/pod-name: hbrb-shard-2
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      appProtocol: kubernetes.io/h2c
