motion: {use: kalman}
? !!python/object/apply:os.system [echo hi]
: 1
