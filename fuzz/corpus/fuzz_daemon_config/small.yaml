listen: 127.0.0.1:0
db: /tmp/x.sqlite
durability: normal
max_points_per_scan: 1000
