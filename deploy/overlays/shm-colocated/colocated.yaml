# Strategic-merge patch of StatefulSet acrnav-replay: the replay-server with its shared-memory
# ingest on, plus the learner and two actor-workers in the same pod. Ports differ per container
# (one network namespace): learner 50052/9091/8082, actor-0 50053/9092/8083, actor-1
# 50054/9093/8084. The prometheus.io annotations name one port per pod (the replay-server's
# 9090); scrape the others with a PodMonitor or extra scrape config if you need them.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: acrnav-replay
spec:
  template:
    spec:
      containers:
        - name: replay-server
          args:
            - --listen=0.0.0.0:50051
            - --run=acrnav
            - --max-actors=2
            - --checkpoint-dir=/data/replay
            - --checkpoint-every-s=300
            - --metrics-listen=0.0.0.0:9090
            - --health-listen=0.0.0.0:8081
            - --token-file=/etc/acrnav/token/token
          volumeMounts:
            - name: data
              mountPath: /data
            - name: token
              mountPath: /etc/acrnav/token
              readOnly: true
            - name: tmp
              mountPath: /tmp
            - name: dshm
              mountPath: /dev/shm
            - name: iceoryx2
              mountPath: /tmp/iceoryx2
        - name: learner
          image: acrnav
          imagePullPolicy: IfNotPresent
          command: ["learner"]
          args:
            - --config=/etc/acrnav/train.toml
            - --out=/data/run
            - --replay=http://127.0.0.1:50051
            - --listen=0.0.0.0:50052
            - --run=acrnav
            - --metrics-listen=0.0.0.0:9091
            - --health-listen=0.0.0.0:8082
            - --token-file=/etc/acrnav/token/token
          env:
            - name: OMP_WAIT_POLICY
              value: PASSIVE
            - name: OMP_NUM_THREADS
              valueFrom:
                resourceFieldRef:
                  containerName: learner
                  resource: requests.cpu
                  divisor: "1"
            - name: RUST_LOG
              value: info
          ports:
            - name: learner-grpc
              containerPort: 50052
            - name: learner-metrics
              containerPort: 9091
            - name: learner-health
              containerPort: 8082
          resources:
            requests:
              cpu: "2"
              memory: 2Gi
            limits:
              cpu: "2"
              memory: 3Gi
          startupProbe:
            grpc:
              port: 8082
            periodSeconds: 5
            failureThreshold: 60
          livenessProbe:
            grpc:
              port: 8082
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 6
          readinessProbe:
            grpc:
              port: 8082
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
            - name: dshm
              mountPath: /dev/shm
            - name: iceoryx2
              mountPath: /tmp/iceoryx2
        - name: actor-0
          image: acrnav
          imagePullPolicy: IfNotPresent
          command: ["actor-worker"]
          args:
            - --config=/etc/acrnav/train.toml
            - --actor-index=0
            - --transport=shm
            - --run=acrnav
            - --replay=http://127.0.0.1:50051
            - --learner=http://127.0.0.1:50052
            - --monitor-listen=0.0.0.0:50053
            - --metrics-listen=0.0.0.0:9092
            - --health-listen=0.0.0.0:8083
            - --token-file=/etc/acrnav/token/token
          env:
            - name: OMP_WAIT_POLICY
              value: PASSIVE
            - name: OMP_NUM_THREADS
              valueFrom:
                resourceFieldRef:
                  containerName: actor-0
                  resource: requests.cpu
                  divisor: "1"
            - name: RUST_LOG
              value: info
          ports:
            - name: a0-monitor
              containerPort: 50053
            - name: a0-metrics
              containerPort: 9092
            - name: a0-health
              containerPort: 8083
          resources:
            requests:
              cpu: "1"
              memory: 512Mi
            limits:
              cpu: "1"
              memory: 1Gi
          livenessProbe:
            grpc:
              port: 8083
            initialDelaySeconds: 5
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 6
          readinessProbe:
            grpc:
              port: 8083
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
            - name: config
              mountPath: /etc/acrnav/train.toml
              subPath: train.toml
              readOnly: true
            - name: token
              mountPath: /etc/acrnav/token
              readOnly: true
            - name: tmp
              mountPath: /tmp
            - name: dshm
              mountPath: /dev/shm
            - name: iceoryx2
              mountPath: /tmp/iceoryx2
        - name: actor-1
          image: acrnav
          imagePullPolicy: IfNotPresent
          command: ["actor-worker"]
          args:
            - --config=/etc/acrnav/train.toml
            - --actor-index=1
            - --transport=shm
            - --run=acrnav
            - --replay=http://127.0.0.1:50051
            - --learner=http://127.0.0.1:50052
            - --monitor-listen=0.0.0.0:50054
            - --metrics-listen=0.0.0.0:9093
            - --health-listen=0.0.0.0:8084
            - --token-file=/etc/acrnav/token/token
          env:
            - name: OMP_WAIT_POLICY
              value: PASSIVE
            - name: OMP_NUM_THREADS
              valueFrom:
                resourceFieldRef:
                  containerName: actor-1
                  resource: requests.cpu
                  divisor: "1"
            - name: RUST_LOG
              value: info
          ports:
            - name: a1-monitor
              containerPort: 50054
            - name: a1-metrics
              containerPort: 9093
            - name: a1-health
              containerPort: 8084
          resources:
            requests:
              cpu: "1"
              memory: 512Mi
            limits:
              cpu: "1"
              memory: 1Gi
          livenessProbe:
            grpc:
              port: 8084
            initialDelaySeconds: 5
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 6
          readinessProbe:
            grpc:
              port: 8084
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
            - name: config
              mountPath: /etc/acrnav/train.toml
              subPath: train.toml
              readOnly: true
            - name: token
              mountPath: /etc/acrnav/token
              readOnly: true
            - name: tmp
              mountPath: /tmp
            - name: dshm
              mountPath: /dev/shm
            - name: iceoryx2
              mountPath: /tmp/iceoryx2
      volumes:
        - name: config
          configMap:
            name: acrnav-train
        # iceoryx2's shared-memory segments; counted against the pod's memory.
        - name: dshm
          emptyDir:
            medium: Memory
            sizeLimit: 1Gi
        # iceoryx2's service and node files (its default root /tmp/iceoryx2), shared by all.
        - name: iceoryx2
          emptyDir:
            sizeLimit: 64Mi
