# The fleet's one gRPC address: nginx routes vocabulary calls round-robin,
# database calls by the consistent hash of x-hbrb-database, training to
# shard 0 (router/nginx.conf, from deploy/nginx/render_config.sh). Ports
# 8100-8102 reach one shard each (ListDatabases across the fleet).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: hbrb-router
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: hbrb
      app.kubernetes.io/component: router
  template:
    metadata:
      labels:
        app.kubernetes.io/name: hbrb
        app.kubernetes.io/component: router
    spec:
      containers:
        - name: nginx
          image: nginx:1.22
          command: ["nginx", "-c", "/etc/hbrb-router/nginx.conf", "-g", "daemon off;"]
          ports:
            - name: grpc
              containerPort: 8080
            - name: shard-0
              containerPort: 8100
            - name: shard-1
              containerPort: 8101
            - name: shard-2
              containerPort: 8102
          volumeMounts:
            - name: config
              mountPath: /etc/hbrb-router
              readOnly: true
          # Health through the router reaches a vocabulary replica.
          readinessProbe:
            grpc:
              port: 8080
            periodSeconds: 5
          livenessProbe:
            tcpSocket:
              port: 8080
            periodSeconds: 10
          resources:
            requests:
              cpu: 500m
              memory: 64Mi
            limits:
              memory: 256Mi
      volumes:
        - name: config
          configMap:
            name: hbrb-router-config
---
apiVersion: v1
kind: Service
metadata:
  name: hbrb-router
spec:
  selector:
    app.kubernetes.io/name: hbrb
    app.kubernetes.io/component: router
  ports:
    - name: grpc
      port: 8080
      targetPort: grpc
      appProtocol: kubernetes.io/h2c
    - name: shard-0
      port: 8100
      targetPort: shard-0
    - name: shard-1
      port: 8101
      targetPort: shard-1
    - name: shard-2
      port: 8102
      targetPort: shard-2
