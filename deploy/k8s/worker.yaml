# Simulation workers: stateless, scale freely
#   kubectl -n flapfarm scale deployment/flapfarm-worker --replicas=20
# Each pod runs --capacity evaluations at once (match it to the CPU request).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: flapfarm-worker
  labels:
    app.kubernetes.io/name: flapfarm-worker
    app.kubernetes.io/part-of: flapfarm
spec:
  replicas: 4
  selector:
    matchLabels:
      app.kubernetes.io/name: flapfarm-worker
  template:
    metadata:
      labels:
        app.kubernetes.io/name: flapfarm-worker
        app.kubernetes.io/part-of: flapfarm
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9101"
        prometheus.io/path: /metrics
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      # SIGTERM: stop leasing, finish and report running jobs, Drain, exit 0.
      terminationGracePeriodSeconds: 60
      containers:
        - name: worker
          image: flapfarm:latest
          args: ["flapfarm-worker", "--capacity", "2"]
          env:
            - name: FLAPFARM_COORDINATOR
              value: https://flapfarm-coordinator:50051
            - name: FLAPFARM_TLS_CA
              value: /etc/flapfarm/ca/ca.crt
            - name: FLAPFARM_TOKEN_FILE
              value: /etc/flapfarm/token/token
            - name: FLAPFARM_METRICS_LISTEN
              value: 0.0.0.0:9101
            - name: FLAPFARM_WORKER_NAME
              valueFrom:
                fieldRef:
                  fieldPath: metadata.name
            - name: FLAPFARM_LOG_FORMAT
              value: json
            - name: RUST_LOG
              value: info
          ports:
            - name: metrics
              containerPort: 9101
          # /ready answers 200 while the worker is registered with the coordinator.
          readinessProbe:
            httpGet:
              path: /ready
              port: metrics
            periodSeconds: 5
          livenessProbe:
            httpGet:
              path: /healthz
              port: metrics
            periodSeconds: 10
            failureThreshold: 6
          resources:
            requests:
              cpu: "2"
              memory: 256Mi
            limits:
              cpu: "2"
              memory: 1Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: ca
              mountPath: /etc/flapfarm/ca
              readOnly: true
            - name: token
              mountPath: /etc/flapfarm/token
              readOnly: true
      volumes:
        - name: ca
          secret:
            secretName: flapfarm-ca
        - name: token
          secret:
            secretName: flapfarm-worker-token
