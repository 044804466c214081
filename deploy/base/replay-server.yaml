# The replay-server: the 2e6-transition replay buffer (2e6 x 366 B ~ 730 MB resident) behind gRPC,
# checkpointed to the PVC every 300 s and on shutdown, restored on start. One replica: actors and
# the learner address it as acrnav-replay-0.acrnav-replay (the headless Service's pod record).
apiVersion: v1
kind: Service
metadata:
  name: acrnav-replay
  labels:
    app.kubernetes.io/name: acrnav
    app.kubernetes.io/component: replay-server
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/name: acrnav
    app.kubernetes.io/component: replay-server
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      appProtocol: grpc
    - name: metrics
      port: 9090
      targetPort: metrics
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: acrnav-replay
  labels:
    app.kubernetes.io/name: acrnav
    app.kubernetes.io/component: replay-server
spec:
  serviceName: acrnav-replay
  replicas: 1
  podManagementPolicy: Parallel
  selector:
    matchLabels:
      app.kubernetes.io/name: acrnav
      app.kubernetes.io/component: replay-server
  template:
    metadata:
      labels:
        app.kubernetes.io/name: acrnav
        app.kubernetes.io/component: replay-server
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9090"
        prometheus.io/path: /metrics
    spec:
      # Time for the final checkpoint of a full buffer on SIGTERM.
      terminationGracePeriodSeconds: 120
      enableServiceLinks: false
      # acrnav never calls the Kubernetes API: no service-account token in the pod.
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        fsGroupChangePolicy: OnRootMismatch
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: replay-server
          image: acrnav
          imagePullPolicy: IfNotPresent
          command: ["replay-server"]
          args:
            - --listen=0.0.0.0:50051
            - --no-shm
            - --checkpoint-dir=/data/replay
            - --checkpoint-every-s=300
            - --metrics-listen=0.0.0.0:9090
            - --health-listen=0.0.0.0:8081
            - --token-file=/etc/acrnav/token/token
          env:
            - name: OMP_WAIT_POLICY
              value: PASSIVE
            - name: OMP_NUM_THREADS
              valueFrom:
                resourceFieldRef:
                  containerName: replay-server
                  resource: requests.cpu
                  divisor: "1"
            - name: RUST_LOG
              value: info
          ports:
            - name: grpc
              containerPort: 50051
            - name: metrics
              containerPort: 9090
            - name: health
              containerPort: 8081
          resources:
            requests:
              cpu: "1"
              memory: 2Gi
            limits:
              cpu: "2"
              memory: 3Gi
          # Restoring a full checkpoint takes a while: liveness starts after the first success.
          startupProbe:
            grpc:
              port: 8081
            periodSeconds: 5
            failureThreshold: 60
          livenessProbe:
            grpc:
              port: 8081
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 6
          readinessProbe:
            grpc:
              port: 8081
              service: ""
            periodSeconds: 5
            timeoutSeconds: 3
          securityContext:
            runAsNonRoot: true
            runAsUser: 10001
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: data
              mountPath: /data
            - name: token
              mountPath: /etc/acrnav/token
              readOnly: true
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: token
          secret:
            secretName: acrnav-token
            defaultMode: 0440
        - name: tmp
          emptyDir:
            sizeLimit: 256Mi
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            # A checkpoint of a full buffer (~730 MB) plus its temporary copy while it is written.
            storage: 10Gi
