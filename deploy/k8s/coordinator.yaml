# One coordinator (it holds the running campaigns: never more than one replica) over
# PostgreSQL, TLS and role tokens from Secrets, metrics and readiness on port 9100.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: flapfarm-coordinator
  labels:
    app.kubernetes.io/name: flapfarm-coordinator
    app.kubernetes.io/part-of: flapfarm
spec:
  replicas: 1
  strategy:
    type: Recreate
  selector:
    matchLabels:
      app.kubernetes.io/name: flapfarm-coordinator
  template:
    metadata:
      labels:
        app.kubernetes.io/name: flapfarm-coordinator
        app.kubernetes.io/part-of: flapfarm
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9100"
        prometheus.io/path: /metrics
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      # SIGTERM: the coordinator asks workers to drain and stops; campaigns resume at
      # the next start.
      terminationGracePeriodSeconds: 30
      containers:
        - name: coordinator
          image: flapfarm:latest
          args: ["flapfarm", "coordinator", "--config", "/etc/flapfarm/coordinator.toml"]
          env:
            - name: FLAPFARM_DB
              valueFrom:
                secretKeyRef:
                  name: flapfarm-db
                  key: url
            # The least-privilege role of user SQL (`flapfarm db create-reader-role`);
            # without it Query runs as FLAPFARM_DB's role, refused if that is privileged.
            - name: FLAPFARM_QUERY_DB
              valueFrom:
                secretKeyRef:
                  name: flapfarm-db
                  key: query_url
                  optional: true
            - name: FLAPFARM_LOG_FORMAT
              value: json
            - name: RUST_LOG
              value: info
          ports:
            - name: grpc
              containerPort: 50051
            - name: metrics
              containerPort: 9100
          # /ready answers 200 once the store is open and campaigns are resumed (gRPC
          # health says SERVING from the same moment); /healthz while the process lives.
          readinessProbe:
            httpGet:
              path: /ready
              port: metrics
            periodSeconds: 2
          livenessProbe:
            httpGet:
              path: /healthz
              port: metrics
            periodSeconds: 10
            failureThreshold: 6
          resources:
            requests:
              cpu: "1"
              memory: 512Mi
            limits:
              memory: 2Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: config
              mountPath: /etc/flapfarm/coordinator.toml
              subPath: coordinator.toml
              readOnly: true
            - name: tls
              mountPath: /etc/flapfarm/tls
              readOnly: true
            - name: tokens
              mountPath: /etc/flapfarm/tokens
              readOnly: true
      volumes:
        - name: config
          configMap:
            name: flapfarm-config
        - name: tls
          secret:
            secretName: flapfarm-tls
        - name: tokens
          secret:
            secretName: flapfarm-tokens
---
apiVersion: v1
kind: Service
metadata:
  name: flapfarm-coordinator
  labels:
    app.kubernetes.io/name: flapfarm-coordinator
    app.kubernetes.io/part-of: flapfarm
spec:
  selector:
    app.kubernetes.io/name: flapfarm-coordinator
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
    - name: metrics
      port: 9100
      targetPort: metrics
