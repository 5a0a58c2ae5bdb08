from logscan_evalgen.generate import main

main()
