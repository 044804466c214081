# The learner: samples batches from the replay-server, runs the updates, serves versioned
# policies (Policy.Watch) to the actors, checkpoints to its PVC (/data/run/learner) every 60 s
# and on shutdown, and resumes from it on restart.
apiVersion: v1
kind: Service
metadata:
  name: acrnav-learner
  labels:
    app.kubernetes.io/name: acrnav
    app.kubernetes.io/component: learner
spec:
  selector:
    app.kubernetes.io/name: acrnav
    app.kubernetes.io/component: learner
  ports:
    - name: grpc
      port: 50052
      targetPort: grpc
      appProtocol: grpc
    - name: metrics
      port: 9090
      targetPort: metrics
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: acrnav-learner
  labels:
    app.kubernetes.io/name: acrnav
    app.kubernetes.io/component: learner
spec:
  serviceName: acrnav-learner
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: acrnav
      app.kubernetes.io/component: learner
  template:
    metadata:
      labels:
        app.kubernetes.io/name: acrnav
        app.kubernetes.io/component: learner
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9090"
        prometheus.io/path: /metrics
    spec:
      terminationGracePeriodSeconds: 60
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
        - name: learner
          image: acrnav
          imagePullPolicy: IfNotPresent
          command: ["learner"]
          args:
            - --config=/etc/acrnav/train.toml
            - --out=/data/run
            - --replay=http://acrnav-replay-0.acrnav-replay:50051
            - --listen=0.0.0.0:50052
            - --no-shm
            - --metrics-listen=0.0.0.0:9090
            - --health-listen=0.0.0.0:8081
            - --token-file=/etc/acrnav/token/token
          env:
            - name: OMP_WAIT_POLICY
              value: PASSIVE
            # libtorch's intra-op threads = the CPU request (rounded up).
            - name: OMP_NUM_THREADS
              valueFrom:
                resourceFieldRef:
                  containerName: learner
                  resource: requests.cpu
                  divisor: "1"
            - name: RUST_LOG
              value: info
          ports:
            - name: grpc
              containerPort: 50052
            - name: metrics
              containerPort: 9090
            - name: health
              containerPort: 8081
          resources:
            requests:
              cpu: "2"
              memory: 2Gi
            limits:
              cpu: "2"
              memory: 3Gi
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
            - name: config
              mountPath: /etc/acrnav/train.toml
              subPath: train.toml
              readOnly: true
            - name: token
              mountPath: /etc/acrnav/token
              readOnly: true
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: config
          configMap:
            name: acrnav-train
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
            storage: 5Gi
